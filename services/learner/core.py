"""The learner service's core, without its bus: train on sample batches, version weights, checkpoint.

Versions: the first publication of a fresh folder is version 0 (the initial weights); each later one is
the next integer, and a version names one set of weights. Before weights go out under a version, that
version is written durably to `folder/published.json`, so a learner killed at any moment and restarted
on the same folder never reuses a version that may have been seen: it resumes from its checkpoint and
publishes the restored weights under the next version after the highest it ever published (so every
actor swaps them in, instead of keeping weights the learner no longer has), then counts up from there.
"""

from __future__ import annotations

import json
import uuid
from pathlib import Path
from typing import Any

import torch

from common.errors import InstructioNetError, WireError
from common.policy.batch import collate
from common.policy.network import InstructioNet
from common.train import checkpoint
from common.train.checkpoint import write_atomic
from common.train.config import train_preset
from common.train.learner import Learner
from common.train.loop import policy_config_for
from common.wire.convert import training_pairs
from common.wire.messages import SampleBatch, Weights
from common.wire.weights import to_weights

PUBLISHED = "published.json"
"""The folder's record of the highest policy version ever published (written before each publication)."""

KIND = "learner"
"""Marks a learner checkpoint (a one-process Trainer's checkpoint is another thing)."""


class LearnerError(InstructioNetError, ValueError):
    """A learner that cannot start as asked: an unusable device or bad settings."""


def resolve_device(device: str) -> torch.device:
    """The torch device of "auto" (CUDA if there is one, else CPU), "cpu" or "cuda".

    Raises:
        LearnerError: another name, or "cuda" on a machine without CUDA.
    """
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if device not in ("cpu", "cuda"):
        raise LearnerError(f"device must be auto, cpu or cuda, got {device!r}")
    if device == "cuda" and not torch.cuda.is_available():
        raise LearnerError("device cuda: no CUDA device is available here (use auto or cpu)")
    return torch.device(device)


class LearnerCore:
    """The preset's policy and its AdamW learner, with counters that survive restarts.

    Use: `step(batch)` per SampleBatch; when `should_publish`, `publish()` gives the Weights to send;
    when `should_checkpoint`, `save()`; `save()` once more on stop.

    Args:
        preset: the training preset (common.train.config.PRESETS): policy, optimiser, dataset.
        folder: the learner's folder: its checkpoint and published-version record; a checkpoint
            there is resumed (it must be of the same preset).
        device: "auto", "cpu" or "cuda" (bfloat16 autocast on CUDA).
        publish_every: train steps between publications (K).
        checkpoint_every: train steps between checkpoints (N).
        name: this learner's name; its run id is `name-<8 hex digits>`, new per process start.

    Raises:
        LearnerError, TrainConfigError, CheckpointError: bad settings, an unknown preset, or a folder
            holding another preset's or a corrupt checkpoint.
    """

    def __init__(
        self,
        preset: str,
        folder: str | Path,
        *,
        device: str = "auto",
        publish_every: int = 50,
        checkpoint_every: int = 200,
        name: str = "learner",
    ) -> None:
        for flag, value in (("publish_every", publish_every), ("checkpoint_every", checkpoint_every)):
            if value < 1:
                raise LearnerError(f"{flag} must be >= 1, got {value}")
        self.preset = preset
        self.config = train_preset(preset)
        self.folder = Path(folder)
        self.device = resolve_device(device)
        self.publish_every = publish_every
        self.checkpoint_every = checkpoint_every
        self.learner_run_id = f"{name}-{uuid.uuid4().hex[:8]}"
        torch.manual_seed(self.config.seed)
        self.policy_config = policy_config_for(self.config)
        self.model = InstructioNet(self.policy_config).to(self.device)
        self.learner = Learner(self.model, self.config, self.device)
        self.train_steps = 0
        self.samples = 0
        self.policy_version = 0
        """The newest version published (or, before this process's first publication, to publish)."""
        self.resumed = (self.folder / checkpoint.WEIGHTS).exists()
        if self.resumed:
            self._restore()
        self._published_before = self.folder.joinpath(PUBLISHED).exists()
        self.policy_version = max(self.policy_version, self._published_record())
        self._published_step: int | None = None
        self._saved_step = self.train_steps

    # -- training --------------------------------------------------------------------------------

    def step(self, batch: SampleBatch) -> dict[str, float]:
        """One AdamW step on the batch's transitions; the learner's figures plus `policy_lag_versions`.

        Raises:
            WireError: ("bad_field") a batch that cannot be trained on: empty, an image that does not
                decompress, a label outside the policy's heads. Nothing was trained or counted.
        """
        if not batch.transitions:
            raise WireError("bad_field", "an empty sample batch")
        try:
            policy_batch = collate(training_pairs(batch), self.policy_config, self.device)
        except ValueError as exc:  # training_pairs and collate (PolicyError) name the bad transition
            raise WireError("bad_field", f"a sample batch cannot be trained on: {exc}") from None
        figures = self.learner.step(policy_batch, frames=batch.inserted_total)
        self.train_steps += 1
        self.samples += len(batch.transitions)
        acted = sum(t.policy_version for t in batch.transitions) / len(batch.transitions)
        figures["policy_lag_versions"] = self.policy_version - acted
        return figures

    # -- publishing and checkpoints --------------------------------------------------------------

    @property
    def should_publish(self) -> bool:
        """Nothing published yet by this process, or a multiple of publish_every steps reached since."""
        if self._published_step is None:
            return True
        return self.train_steps % self.publish_every == 0 and self.train_steps != self._published_step

    def publish(self) -> Weights:
        """The current weights under the next version (0 only for a fresh folder's first publication).

        The version is on disk before this returns, so a restart can never publish it again.
        """
        if self._published_step is not None or self._published_before:
            self.policy_version += 1
        self._published_step = self.train_steps
        record = {"policy_version": self.policy_version, "learner_run_id": self.learner_run_id}
        self.folder.mkdir(parents=True, exist_ok=True)
        write_atomic(self.folder / PUBLISHED, json.dumps(record).encode())
        return to_weights(self.model, self.learner_run_id, self.policy_version)

    @property
    def should_checkpoint(self) -> bool:
        """A multiple of checkpoint_every steps reached and not saved yet."""
        return self.train_steps % self.checkpoint_every == 0 and self.train_steps != self._saved_step

    def save(self) -> None:
        """Write the checkpoint atomically (model, optimiser, counters, torch RNG)."""
        weights: dict[str, Any] = {
            "kind": KIND,
            "preset": self.preset,
            "train_config": self.config.as_dict(),
            "policy_config": self.policy_config.as_dict(),
            "model": self.model.state_dict(),
            "optimizer": self.learner.optimizer.state_dict(),
            "counters": {
                "train_steps": self.train_steps,
                "samples": self.samples,
                "policy_version": self.policy_version,
            },
            "torch_rng": torch.get_rng_state(),
        }
        checkpoint.save(self.folder, weights, {"learner_run_id": self.learner_run_id})
        self._saved_step = self.train_steps

    def _restore(self) -> None:
        found = checkpoint.load(self.folder).weights
        where = self.folder / checkpoint.WEIGHTS
        if found.get("kind") != KIND:
            raise checkpoint.CheckpointError(
                f"{where}: not a learner checkpoint; give the learner its own --dir"
            )
        if found.get("preset") != self.preset or found.get("train_config") != self.config.as_dict():
            raise checkpoint.CheckpointError(
                f"{where}: a checkpoint of preset {found.get('preset')!r}, not {self.preset!r} as asked; "
                "use another --dir to start afresh"
            )
        self.model.load_state_dict(found["model"])
        self.learner.optimizer.load_state_dict(found["optimizer"])
        counters = found["counters"]
        self.train_steps = self.learner.steps = int(counters["train_steps"])
        self.samples = int(counters["samples"])
        self.policy_version = int(counters["policy_version"])
        torch.set_rng_state(found["torch_rng"])

    def _published_record(self) -> int:
        """The highest version the folder records as published (0 when none was)."""
        path = self.folder / PUBLISHED
        if not path.exists():
            return 0
        try:
            version = json.loads(path.read_text())["policy_version"]
        except (ValueError, KeyError, TypeError) as exc:
            raise checkpoint.CheckpointError(f"{path}: not a published-version record ({exc})") from None
        if not isinstance(version, int) or version < 0:
            raise checkpoint.CheckpointError(f"{path}: policy_version {version!r} is not an integer >= 0")
        return version
