"""The one-process online trainer (paper Algorithm 2): epochs of new env steps, then training samples."""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from common.bricks.catalog import catalog
from common.env.break_and_make import BreakAndMakeEnv
from common.env.config import EnvConfig
from common.env.scenes import open_scenes
from common.policy.act import LearnedPolicy
from common.policy.batch import collate
from common.policy.config import PolicyConfig, preset
from common.policy.network import InstructioNet
from common.render.protocol import SceneRenderer
from common.rollout.policy import Mixture
from common.rollout.pool import EnvPool
from common.rollout.seeding import generator_state, set_generator_state
from common.train import checkpoint
from common.train.config import TrainConfig
from common.train.learner import Learner
from common.train.replay import ReplayStore

_SAMPLING = 0x5A3
"""Second word of the replay-sampling generator's seed."""


def policy_config_for(config: TrainConfig) -> PolicyConfig:
    """The policy a run of `config` trains: its preset, heads sized to the dataset's palette and shapes.

    Needs no env (the learner service has none): the palette is that of the scenes the run's env opens.

    Raises:
        ValueError: the preset reads images of another size than the run's env makes.
    """
    env = EnvConfig(dataset=config.dataset, split="train", **config.env)
    scenes = (
        open_scenes(path=env.dataset_path)
        if env.dataset_path is not None
        else open_scenes(env.dataset, env.dataset_seed)
    )
    found = preset(
        config.policy,
        **{
            "num_colors": len(scenes.colors),
            "num_shapes": catalog().max_class_id + 1,
            **config.policy_overrides,
        },
    )
    if found.image_size != env.image_size:
        raise ValueError(f"the policy reads {found.image_size}px images, the env makes {env.image_size}px")
    return found


class Trainer:
    """Algorithm 2 in one process: an EnvPool acting with the alpha mixture, a replay store, a learner.

    Each epoch adds `steps_per_epoch` new transitions (rounded up to whole ticks of the pool) labelled
    by the expert, whoever acted, then trains on `samples_per_epoch` samples drawn uniformly from the
    replay in batches, then bumps the policy version. Everything a run does is in `out`: `log.jsonl`
    (one line per epoch), `curve.png`, and the checkpoint (`checkpoint.pt`, `state.msgpack`).

    Args:
        config: the run.
        out: the run directory; an existing checkpoint there is resumed exactly.
        device: "cpu" or "cuda".
        renderer: builds one renderer per env (default: the EGL renderer); tests pass a fake.
    """

    def __init__(
        self,
        config: TrainConfig,
        out: str | Path,
        device: str = "cpu",
        renderer: Callable[[], SceneRenderer] | None = None,
    ) -> None:
        self.config = config
        self.out = Path(out)
        self.out.mkdir(parents=True, exist_ok=True)
        self.device = torch.device(device)
        torch.manual_seed(config.seed)
        self.envs = [
            BreakAndMakeEnv(
                renderer=None if renderer is None else renderer(),
                dataset=config.dataset,
                split="train",
                **config.env,
            )
            for _ in range(config.envs)
        ]
        self.policy_config = policy_config_for(config)
        self.model = InstructioNet(self.policy_config).to(self.device)
        self.learner = Learner(self.model, config, self.device)
        self.policy = LearnedPolicy(self.model, self.device, sample=True)
        self.behaviour = Mixture(config.alpha, self.policy)
        self.pool = EnvPool(self.envs, seed=config.seed)
        self.replay = ReplayStore(config.replay_size)
        self.rng = np.random.default_rng([config.seed, _SAMPLING])
        self.counters = {"frames": 0, "samples": 0, "train_steps": 0, "epochs": 0, "episodes": 0}
        self._ended: list[dict[str, float]] = []
        if (self.out / checkpoint.WEIGHTS).exists():
            self.resume()

    # -- Algorithm 2 -----------------------------------------------------------------------------

    def collect(self, steps: int) -> dict[str, float]:
        """At least `steps` new labelled transitions into the replay; rollout statistics."""
        start, taken = time.perf_counter(), 0
        expert_seconds = 0.0
        while taken < steps:
            for step in self.pool.tick(self.behaviour):
                assert step.expert is not None  # the pool labels every state
                self.replay.add(step)
                expert_seconds += step.expert_seconds
                taken += 1
                if step.last:
                    assert step.scores is not None
                    self._ended.append({**step.scores.as_dict(), "gave_up": float(step.gave_up)})
        self.counters["frames"] += taken
        seconds = time.perf_counter() - start
        return {"env_steps_per_s": taken / seconds, "expert_ms": 1000 * expert_seconds / taken}

    def train(self, samples: int) -> dict[str, float]:
        """`samples` replay samples in batches of batch_size; mean of each logged figure."""
        batches = math.ceil(samples / self.config.batch_size)
        sums: dict[str, float] = {}
        counts: dict[str, int] = {}
        start = time.perf_counter()
        for _ in range(batches):
            drawn = self.replay.sample_pairs(self.config.batch_size, self.rng)
            batch = collate(drawn, self.policy_config, self.device)
            for name, value in self.learner.step(batch, self.counters["frames"]).items():
                sums[name] = sums.get(name, 0.0) + value
                counts[name] = counts.get(name, 0) + 1
            self.counters["samples"] += len(drawn)
            self.counters["train_steps"] += 1
        seconds = time.perf_counter() - start
        means = {name: sums[name] / counts[name] for name in sums if not name.startswith("count/")}
        return {**means, "train_samples_per_s": batches * self.config.batch_size / seconds}

    def epoch(self) -> dict[str, Any]:
        """Collect, train, bump the policy version; the epoch's log record."""
        start = time.perf_counter()
        rollout = self.collect(self.config.steps_per_epoch)
        training = self.train(self.config.samples_per_epoch)
        self.policy.version += 1
        self.counters["epochs"] += 1
        ended, self._ended = self._ended, []
        self.counters["episodes"] += len(ended)
        record: dict[str, Any] = {
            **self.counters,
            "policy_version": self.policy.version,
            "epoch_seconds": time.perf_counter() - start,
            "replay_size": len(self.replay),
            **rollout,
            **training,
            "episodes_ended": len(ended),
        }
        for name in ("f1b", "f1e", "f1a", "aed", "gave_up"):
            if ended:
                record[f"rollout_{name}"] = float(np.mean([e[name] for e in ended]))
        with open(self.out / "log.jsonl", "a", encoding="utf-8") as handle:
            handle.write(json.dumps(record) + "\n")
        return record

    def run(self, *, frames: int | None = None, minutes: float | None = None, progress: bool = True) -> None:
        """Epochs until `frames` env steps (default: the config's total) or `minutes` of wall time."""
        target = self.config.total_frames if frames is None else frames
        deadline = None if minutes is None else time.monotonic() + 60 * minutes
        bar = tqdm(
            total=target, initial=min(self.counters["frames"], target), unit="frame", disable=not progress
        )
        try:
            while self.counters["frames"] < target and (deadline is None or time.monotonic() < deadline):
                record = self.epoch()
                self.save()
                bar.update(min(record["frames"], target) - bar.n)
                bar.set_postfix(loss=f"{record['loss']:.3f}", version=record["policy_version"])
        finally:
            bar.close()
        from common.train.curve import plot_curve

        plot_curve(self.out / "log.jsonl", self.out / "curve.png", title=self.describe())

    def describe(self) -> str:
        """One line naming the run, for plots and logs."""
        c = self.config
        return f"{c.dataset}, policy {c.policy}, alpha {c.alpha}, {c.envs} envs, seed {c.seed}"

    # -- checkpoints -----------------------------------------------------------------------------

    def save(self) -> None:
        """Write the checkpoint atomically: everything needed to continue exactly."""
        weights = {
            "train_config": self.config.as_dict(),
            "policy_config": self.policy_config.as_dict(),
            "model": self.model.state_dict(),
            "optimizer": self.learner.optimizer.state_dict(),
            "counters": dict(self.counters),
            "learner_steps": self.learner.steps,
            "policy_version": self.policy.version,
            "torch_rng": torch.get_rng_state(),
        }
        state = {
            "replay": self.replay.state(),
            "pool": self.pool.state(),
            "sampling_rng": generator_state(self.rng),
            "ended": self._ended,
        }
        checkpoint.save(self.out, weights, state)

    def resume(self) -> None:
        """Continue from the checkpoint in `out` (which must be of this run's config)."""
        found = checkpoint.load(self.out)
        weights, state = found.weights, found.state
        assert state is not None
        if weights["train_config"] != self.config.as_dict():
            raise checkpoint.CheckpointError(
                f"{self.out}: the checkpoint is of another training config; use a new --out to start afresh"
            )
        self.model.load_state_dict(weights["model"])
        self.learner.optimizer.load_state_dict(weights["optimizer"])
        self.learner.steps = int(weights["learner_steps"])
        self.counters = {k: int(v) for k, v in weights["counters"].items()}
        self.policy.version = int(weights["policy_version"])
        torch.set_rng_state(weights["torch_rng"])
        self.replay = ReplayStore.from_state(state["replay"])
        self.pool.restore(state["pool"])
        set_generator_state(self.rng, state["sampling_rng"])
        self._ended = list(state["ended"])

    def close(self) -> None:
        """Release the envs."""
        for env in self.envs:
            env.close()


def load_policy(path: str | Path, device: str = "cpu") -> tuple[InstructioNet, TrainConfig, int]:
    """The model of a checkpoint (weights only), its training config and its policy version."""
    weights = checkpoint.load(path, with_state=False).weights
    policy_config = PolicyConfig(**weights["policy_config"])
    model = InstructioNet(policy_config).to(device)
    model.load_state_dict(weights["model"])
    model.eval()
    return model, TrainConfig.from_dict(weights["train_config"]), int(weights["policy_version"])
