"""The one-process online trainer (paper Algorithm 2): rollout pool, replay store, learner core, serially."""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from common.env.break_and_make import BreakAndMakeEnv
from common.env.seeding import generator_state, set_generator_state
from common.policy.act import LearnedPolicy
from common.render.protocol import SceneRenderer
from common.rollout.policy import Mixture
from common.rollout.pool import EnvPool
from common.train.config import TrainConfig
from common.train.learner import LearnerCore
from common.train.probe import HeldOutProbe
from common.train.replay import ReplayStore
from common.train.transitions import transition_from_step

_SAMPLING = 0x5A3
"""Second word of the replay-sampling generator's seed."""


class Trainer:
    """Algorithm 2 in one process: an EnvPool acting with the alpha mixture, a replay store, a learner core.

    These are the cores the services run, here run serially (as Sample Factory's serial runner runs
    its own): each epoch adds `steps_per_epoch` new transitions (rounded up to whole ticks of the pool)
    labelled by the expert, whoever acted, stored in their wire form; then trains the `LearnerCore` on
    `samples_per_epoch` samples drawn uniformly from the replay in batches; then publishes, which
    counts the policy version up as the learner service's publications do. Everything a run does is in
    `out`: `log.jsonl` (one line per epoch), `curve.png`, `published.json` and the checkpoint
    (`checkpoint.pt`, `state.msgpack`, kind "train").

    Args:
        config: the run.
        out: the run directory; an existing checkpoint there is resumed exactly.
        device: "cpu" or "cuda".
        renderer: builds one renderer per env (default: the EGL renderer); tests pass a fake.
        preset: the preset's name, recorded in the checkpoint (None: a config of no preset).
        compile: compile the training forward with `torch.compile` (`LearnerCore`'s flag; off by
            default, not measured on a GPU yet: docs/gpu.md).
    """

    def __init__(
        self,
        config: TrainConfig,
        out: str | Path,
        device: str = "cpu",
        renderer: Callable[[], SceneRenderer] | None = None,
        preset: str | None = None,
        compile: bool = False,
    ) -> None:
        self.config = config
        self.out = Path(out)
        self.out.mkdir(parents=True, exist_ok=True)
        self.core = LearnerCore(
            config, self.out, kind="train", preset=preset, device=device, name="train", compile=compile
        )
        self.model = self.core.model
        self.policy_config = self.core.policy_config
        self.envs = [
            BreakAndMakeEnv(
                renderer=None if renderer is None else renderer(),
                dataset=config.dataset,
                split="train",
                **config.train_env,
            )
            for _ in range(config.envs)
        ]
        self.probe = HeldOutProbe(config, config.heldout_states, renderer) if config.heldout_states else None
        self.policy = LearnedPolicy(self.model, self.core.device, sample=True)
        self.behaviour = Mixture(config.alpha, self.policy)
        self.pool = EnvPool(self.envs, seed=config.seed)
        self.replay = ReplayStore(config.replay_size, config.replay_weights)
        self.rng = np.random.default_rng([config.seed, _SAMPLING])
        self._own = {"frames": 0, "epochs": 0, "episodes": 0}
        self._ended: list[dict[str, float]] = []
        if self.core.restored is not None:
            self._resume(self.core.restored)
        if not self.core.resumed or self.core.published_ahead:
            self.core.publish()  # the initial weights, or restored ones whose version a crash lost
        self.policy.version = self.core.policy_version

    @property
    def counters(self) -> dict[str, int]:
        """frames, samples, train_steps, epochs and episodes so far."""
        return {**self._own, "samples": self.core.samples, "train_steps": self.core.train_steps}

    # -- Algorithm 2 -----------------------------------------------------------------------------

    def collect(self, steps: int) -> dict[str, float]:
        """At least `steps` new labelled transitions into the replay; rollout statistics."""
        start, taken = time.perf_counter(), 0
        expert_seconds = 0.0
        while taken < steps:
            warming = self._own["frames"] + taken < self.config.expert_warmup_frames
            self.behaviour.alpha = 1.0 if warming else self.config.alpha
            for step in self.pool.tick(self.behaviour):
                assert step.expert is not None  # the pool labels every state
                self.replay.insert(*transition_from_step(step))
                expert_seconds += step.expert_seconds
                taken += 1
                if step.last:
                    assert step.scores is not None
                    self._ended.append({**step.scores.as_dict(), "gave_up": float(step.gave_up)})
        self._own["frames"] += taken
        seconds = time.perf_counter() - start
        return {"env_steps_per_s": taken / seconds, "expert_ms": 1000 * expert_seconds / taken}

    def train(self, samples: int) -> dict[str, float]:
        """`samples` replay samples in batches of batch_size; mean of each logged figure."""
        batches = math.ceil(samples / self.config.batch_size)
        sums: dict[str, float] = {}
        counts: dict[str, int] = {}
        start = time.perf_counter()
        for _ in range(batches):
            for name, value in self.core.step(self.replay.sample(self.config.batch_size, self.rng)).items():
                sums[name] = sums.get(name, 0.0) + value
                counts[name] = counts.get(name, 0) + 1
        seconds = time.perf_counter() - start
        means = {name: sums[name] / counts[name] for name in sums if not name.startswith("count/")}
        return {**means, "train_samples_per_s": batches * self.config.batch_size / seconds}

    def epoch(self) -> dict[str, Any]:
        """Collect, train, publish (the next policy version); the epoch's log record."""
        start = time.perf_counter()
        rollout = self.collect(self.config.steps_per_epoch)
        training = self.train(self.config.samples_per_epoch)
        self.policy.version = self.core.publish()
        self._own["epochs"] += 1
        ended, self._ended = self._ended, []
        self._own["episodes"] += len(ended)
        record: dict[str, Any] = {
            **self.counters,
            "policy_version": self.policy.version,
            "epoch_seconds": time.perf_counter() - start,
            "replay_size": len(self.replay),
            **rollout,
            **training,
            **({} if self.probe is None else self.probe.measure(self.model)),
            "episodes_ended": len(ended),
        }
        for name in ("f1b", "f1e", "f1a", "aed", "gave_up"):
            if ended:
                record[f"rollout_{name}"] = float(np.mean([e[name] for e in ended]))
        with open(self.out / "log.jsonl", "a", encoding="utf-8") as handle:
            handle.write(json.dumps(record) + "\n")
        return record

    def run(self, *, frames: int | None = None, minutes: float | None = None, progress: bool = True) -> None:
        """Epochs until `frames` env steps (default: the config's total) or `minutes` of wall time.

        With `minutes` and the config's `lr_cut_budget_fraction`, the lr cut falls at the first epoch
        that starts past that share of the budget (unless a resumed run had placed it already).
        """
        target = self.config.total_frames if frames is None else frames
        start = time.monotonic()
        deadline = None if minutes is None else start + 60 * minutes
        fraction = self.config.lr_cut_budget_fraction
        cut_time = None if minutes is None or fraction is None else start + 60 * minutes * fraction
        if cut_time is not None and not self.core.cut_placed:
            self.core.place_cut(None)  # the frames' cut gives way to the budget's
        bar = tqdm(total=target, initial=min(self._own["frames"], target), unit="frame", disable=not progress)
        try:
            while self._own["frames"] < target and (deadline is None or time.monotonic() < deadline):
                if cut_time is not None and not self.core.cut_placed and time.monotonic() >= cut_time:
                    self.core.place_cut(self._own["frames"])
                record = self.epoch()
                self.save()
                bar.update(min(record["frames"], target) - bar.n)
                bar.set_postfix(loss=f"{record['loss']:.3f}", version=record["policy_version"])
        finally:
            bar.close()
        from common.train.curve import plot_curve  # matplotlib only once a run ends

        plot_curve(self.out / "log.jsonl", self.out / "curve.png", title=self.describe())

    def describe(self) -> str:
        """One line naming the run and the machine it ran on, for plots and logs."""
        from common.train.curve import machine

        c = self.config
        preset = f"preset {self.core.preset}, " if self.core.preset else ""
        return (
            f"{preset}{c.dataset}, policy {c.policy}, alpha {c.alpha}, {c.envs} envs, seed {c.seed}; "
            f"{machine(self.core.device)}"
        )

    # -- checkpoints -----------------------------------------------------------------------------

    def save(self) -> None:
        """Write the checkpoint atomically: everything needed to continue exactly."""
        state = {
            "replay": self.replay.state(),
            "pool": self.pool.state(),
            "sampling_rng": generator_state(self.rng),
            "ended": self._ended,
        }
        self.core.save(counters=dict(self._own), state=state)

    def _resume(self, restored: dict[str, Any]) -> None:
        """Continue from what the core restored (its checkpoint is of this run's kind and config)."""
        counters, state = restored["counters"], restored["state"]
        self._own = {name: int(counters[name]) for name in self._own}
        self.replay = ReplayStore.from_state(state["replay"], self.config.replay_weights)
        self.pool.restore(state["pool"])
        set_generator_state(self.rng, state["sampling_rng"])
        self._ended = list(state["ended"])

    def close(self) -> None:
        """Release the envs."""
        for env in self.envs:
            env.close()
