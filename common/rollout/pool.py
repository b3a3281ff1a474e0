"""EnvPool: K env copies stepped together, one batched act() per tick, episodes restarted as they end."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from common.env.seeding import generator_state, set_generator_state
from common.expert.expert import Expert
from common.rollout.episode import EpisodeRun, Step
from common.rollout.policy import Policy

_POOL = 0x9001
"""Second word of the pool generator's seed (the act() draws), apart from every episode's own."""


def episode_seed(pool_seed: int, episode_id: int) -> int:
    """The reset seed of a pool's episode: distinct per (pool seed, episode id), the same in any process."""
    return int(np.random.SeedSequence([int(pool_seed), int(episode_id)]).generate_state(1)[0])


class EnvPool:
    """The rollout core over K envs (paper: 32), as the trainer and the actors run it.

    Every tick asks the policy once for all K actions (one batched inference for a learned policy),
    steps each env, and starts a new episode in every env whose episode ended (terminated, truncated
    or given up by the expert); episodes whose first state the expert already gives up on are skipped.
    Episode i of the pool resets with `episode_seed(seed, i)` and draws its expert choices from that
    seed; the policy's draws come from the pool's generator. The whole pool is deterministic for a
    seed, and `state()` / `restore()` carry it across a restart exactly.

    Args:
        envs: the env copies (BreakAndMakeEnv, possibly wrapped).
        seed: the pool's seed.
        expert: the labelling expert (default Expert()).
        label: label every state (training); False runs no expert (evaluation).
    """

    def __init__(
        self,
        envs: Sequence[gym.Env[dict[str, Any], dict[str, Any]]],
        *,
        seed: int,
        expert: Expert | None = None,
        label: bool = True,
    ) -> None:
        if not envs:
            raise ValueError("an EnvPool needs at least one env")
        self.envs = list(envs)
        self.seed = int(seed)
        self.expert = expert or Expert()
        self.label = label
        self.rng = np.random.default_rng([self.seed, _POOL])
        self.episodes_started = 0
        self.runs = [self._start(env) for env in self.envs]

    def _run(self, env: gym.Env[dict[str, Any], dict[str, Any]], episode_id: int) -> EpisodeRun:
        return EpisodeRun(
            env,
            seed=episode_seed(self.seed, episode_id),
            expert=self.expert,
            label=self.label,
            episode_id=episode_id,
        )

    def _start(self, env: gym.Env[dict[str, Any], dict[str, Any]]) -> EpisodeRun:
        while True:
            run = self._run(env, self.episodes_started)
            self.episodes_started += 1
            if not run.ended:
                return run

    def tick(self, policy: Policy) -> list[Step]:
        """One step in every env: K Steps, in env order."""
        actions = policy.act([run.input() for run in self.runs], self.rng)
        steps = []
        for j, (run, action) in enumerate(zip(self.runs, actions, strict=True)):
            steps.append(run.advance(action, policy.version))
            if run.ended:
                self.runs[j] = self._start(run.env)
        return steps

    def state(self) -> dict[str, Any]:
        """Plain data (ints, lists, dicts) that `restore` rebuilds this pool from."""
        return {
            "seed": self.seed,
            "rng": generator_state(self.rng),
            "episodes_started": self.episodes_started,
            "runs": [
                {"episode_id": run.episode_id, "actions": [_plain(a) for a in run.actions]}
                for run in self.runs
            ],
        }

    def restore(self, state: dict[str, Any]) -> None:
        """Continue exactly where `state()` was taken.

        Each episode in progress is replayed from its seed and actions (the env and the expert are
        deterministic), then the counters and the generator are restored.
        """
        if int(state["seed"]) != self.seed or len(state["runs"]) != len(self.envs):
            raise ValueError(
                f"pool state is for seed {state['seed']} with {len(state['runs'])} envs, "
                f"this pool has seed {self.seed} and {len(self.envs)}"
            )
        runs = []
        for env, saved in zip(self.envs, state["runs"], strict=True):
            run = self._run(env, int(saved["episode_id"]))
            for action in saved["actions"]:
                run.advance(_action(action), 0)
            runs.append(run)
        self.runs = runs
        self.episodes_started = int(state["episodes_started"])
        set_generator_state(self.rng, state["rng"])


def _plain(action: dict[str, Any]) -> dict[str, Any]:
    return {k: (np.asarray(v).tolist() if isinstance(v, np.ndarray) else int(v)) for k, v in action.items()}


def _action(plain: dict[str, Any]) -> dict[str, Any]:
    return {k: (np.asarray(v, dtype=np.int64) if isinstance(v, list) else int(v)) for k, v in plain.items()}
