"""The one learner core: AdamW steps on wire batches, versions counted as publications, one checkpoint.

The learner service and the one-process Trainer both train through `LearnerCore`. Versions: the first
publication of a fresh folder is version 0 (the initial weights); each later one is the next integer,
and a version names one set of weights. Before weights go out under a version, that version is written
durably to `folder/published.json`, so a learner killed at any moment and restarted on the same folder
never reuses a version that may have been seen: it resumes from its checkpoint, and its next
publication is the next version after the highest it ever published, then it counts up from there.
"""

from __future__ import annotations

import json
import uuid
from collections.abc import Sequence
from contextlib import AbstractContextManager, nullcontext
from pathlib import Path
from typing import Any

import torch

from common.errors import InstructioNetError, PolicyError, WireError
from common.policy.batch import collate
from common.policy.losses import compute_loss
from common.policy.network import InstructioNet
from common.policy.weights import to_weights
from common.train import checkpoint
from common.train.checkpoint import write_atomic
from common.train.config import TrainConfig, TrainConfigError
from common.train.model import policy_config_for
from common.wire.messages import InstructionImage, SampleBatch, Transition, Weights

PUBLISHED = "published.json"
"""The folder's record of the highest policy version ever published (written before each publication)."""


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


def fused_adamw(device: torch.device) -> bool:
    """Whether AdamW runs fused (one kernel for all parameters) on `device`: on CUDA only.

    On the CPU the unfused step is kept: the runs measured there, and their checkpoints, used it.
    """
    return device.type == "cuda"


def adamw(model: InstructioNet, config: TrainConfig, device: torch.device | None = None) -> torch.optim.AdamW:
    """The paper's AdamW; weight decay on matrices only; fused where `device` is CUDA (`fused_adamw`).

    Biases, norms, one-row embeddings and positions are not decayed: decaying those only fights the data.
    `device` is where the model's parameters are (None: the CPU).
    """
    decay: list[torch.nn.Parameter] = []
    other: list[torch.nn.Parameter] = []
    for name, parameter in model.named_parameters():
        (decay if parameter.ndim >= 2 and "positions" not in name else other).append(parameter)
    return torch.optim.AdamW(
        [{"params": decay, "weight_decay": config.weight_decay}, {"params": other, "weight_decay": 0.0}],
        lr=config.lr,
        betas=config.betas,
        fused=True if device is not None and fused_adamw(device) else None,
    )


def autocast(device: torch.device) -> AbstractContextManager[object]:
    """The training step's autocast on `device`: bfloat16 on CUDA, none elsewhere.

    The network keeps its pixel logits, and the losses over them, in float32 under it.
    """
    if device.type == "cuda":
        return torch.autocast("cuda", dtype=torch.bfloat16)
    return nullcontext()


def compile_model(model: InstructioNet) -> InstructioNet:
    """Compile `model`'s forward in place with `torch.compile` (`nn.Module.compile`); returns it.

    In place, so its state_dict, its weights on the wire and its checkpoints keep their names (a
    `torch.compile(model)` wrapper would prefix every key with `_orig_mod.`). Compilation itself runs
    at the first forward. The decoders' row counts change from batch to batch (they run on the rows
    that read them), so shapes are marked dynamic after the first recompile.
    """
    model.compile()
    return model


def _fit_optimizer_state(saved: dict[str, Any], optimizer: torch.optim.Optimizer) -> dict[str, Any]:
    """A saved optimizer state with this optimizer's device flags (`fused`, `foreach`) in its groups.

    `load_state_dict` takes every hyperparameter from the saved groups, these too: a CPU checkpoint
    resumed on CUDA would lose the fused step, and a CUDA one resumed elsewhere would ask for it. The
    flags also decide where each `step` counter is put, so they are set before loading.
    """
    groups = [
        {**group, **{flag: current.get(flag) for flag in ("fused", "foreach") if flag in current}}
        for group, current in zip(saved["param_groups"], optimizer.param_groups, strict=False)
    ]
    return {**saved, "param_groups": groups}


class LearnerCore:
    """A run's policy, its optimiser, and the counters, versions and checkpoint that survive restarts.

    Use: `step(batch)` per SampleBatch; `publish()` when new weights should go out (the service: when
    `should_publish`; the Trainer: after each epoch's training); `save(extra)` to checkpoint, where
    `extra` is what else the caller must restore (the Trainer's replay, pool and generators).

    Args:
        config: the run (policy, optimiser, dataset).
        folder: the checkpoint's and the published-version record's folder; a checkpoint of the same
            kind and config there is resumed.
        kind: "learner" (the service) or "train" (the one-process Trainer): a folder holds one kind.
        preset: the preset's name, recorded in the checkpoint (None: a config of no preset).
        device: "auto", "cpu" or "cuda" (bfloat16 autocast and fused AdamW on CUDA).
        publish_every: train steps between publications when the caller goes by `should_publish` (K).
        checkpoint_every: train steps between checkpoints when it goes by `should_checkpoint` (N).
        name: this learner's name; its run id is `name-<8 hex digits>`, new per process start.
        compile: compile the model's forward with `torch.compile` (`compile_model`); off by default,
            and not measured on a GPU yet (docs/gpu.md).

    Raises:
        LearnerError, CheckpointError: bad settings, or a folder holding another kind's, another
            config's or a corrupt checkpoint.
    """

    def __init__(
        self,
        config: TrainConfig,
        folder: str | Path,
        *,
        kind: str = "learner",
        preset: str | None = None,
        device: str = "auto",
        publish_every: int = 50,
        checkpoint_every: int = 200,
        name: str = "learner",
        compile: bool = False,
    ) -> None:
        for flag, value in (("publish_every", publish_every), ("checkpoint_every", checkpoint_every)):
            if value < 1:
                raise LearnerError(f"{flag} must be >= 1, got {value}")
        if kind not in checkpoint.KINDS:
            raise LearnerError(f"kind must be one of {checkpoint.KINDS}, got {kind!r}")
        self.config = config
        self.folder = Path(folder)
        self.kind = kind
        self.preset = preset
        self.device = resolve_device(device)
        self.publish_every = publish_every
        self.checkpoint_every = checkpoint_every
        self.learner_run_id = f"{name}-{uuid.uuid4().hex[:8]}"
        torch.manual_seed(config.seed)
        self.policy_config = policy_config_for(config)
        self.model = InstructioNet(self.policy_config).to(self.device)
        self.compiled = compile
        """Whether the model's forward is compiled (`compile_model`)."""
        if compile:
            compile_model(self.model)
        self.optimizer = adamw(self.model, config, self.device)
        self.train_steps = 0
        self.samples = 0
        self.skipped_rows = 0
        """Sample rows that could not be trained on and were skipped (this process)."""
        self.lr_cut_frames = config.lr_cut_frames
        """The frame the lr cut falls at (None: none yet): the config's, or where `place_cut` put it."""
        self.placed_cut: int | None = None
        """The frame `place_cut` placed the cut at, or None (kept in the checkpoint)."""
        self.policy_version = 0
        """The newest version published (or, before this process's first publication, to publish)."""
        self.restored: dict[str, Any] | None = None
        """The checkpoint this core resumed from (its counters and plain state), or None."""
        if (self.folder / checkpoint.WEIGHTS).exists():
            self._restore()
        restored_version = self.policy_version
        self._published_before = self.folder.joinpath(PUBLISHED).exists()
        self.policy_version = max(self.policy_version, self._published_record())
        self.published_ahead = self.policy_version > restored_version
        """A version beyond the checkpoint's went out before a restart: the weights it names are lost."""
        self._published_step: int | None = None
        self._saved_step = self.train_steps

    @property
    def resumed(self) -> bool:
        """Whether a checkpoint in `folder` was restored."""
        return self.restored is not None

    # -- training --------------------------------------------------------------------------------

    def place_cut(self, frames: int | None) -> None:
        """Move the lr cut to `frames` env steps (None: hold it until placed), for a cut placed in time.

        A cut placed at a frame is kept in the checkpoint, so a resumed run keeps its schedule.
        """
        self.lr_cut_frames = self.placed_cut = frames

    @property
    def cut_placed(self) -> bool:
        """Whether `place_cut` placed the cut at a frame."""
        return self.placed_cut is not None

    def lr_at(self, frames: int) -> float:
        """The paper's schedule: constant, cut once at `lr_cut_frames` env steps (`place_cut` moves it).

        With `lr_decay_frames`, the cut is a linear ramp over that many frames before it.
        """
        config = self.config
        cut = self.lr_cut_frames
        if cut is None:
            return config.lr
        if frames >= cut:
            return config.lr_after_cut
        start = cut - config.lr_decay_frames
        if frames < start:
            return config.lr
        return config.lr + (config.lr_after_cut - config.lr) * (frames - start) / config.lr_decay_frames

    def step(self, batch: SampleBatch) -> dict[str, float]:
        """One AdamW step on the batch's transitions at `batch.inserted_total` env steps into the run.

        A row that cannot be trained on (an image that does not decompress, a label outside the
        policy's heads, a missing instruction image) is skipped and counted in `skipped_rows`: one
        poisoned row must not cost the batch, nor a poisoned replay the run.

        Returns the loss, per-head losses and accuracies, grad norm, lr, `policy_lag_versions` and
        `skipped_rows` (of this batch).

        Raises:
            WireError: ("bad_field") a batch with no row to train on (empty, or every row bad). Nothing
                was trained or counted but the skipped rows.
        """
        if not batch.transitions:
            raise WireError("bad_field", "an empty sample batch")
        rows, instructions = batch.transitions, batch.instructions
        try:
            policy_batch = collate(rows, instructions, self.policy_config, self.device)
        except PolicyError as exc:  # the rare path: find the rows that can be trained on, one by one
            rows = tuple(t for t in rows if self._trainable(t, instructions))
            self.skipped_rows += len(batch.transitions) - len(rows)
            if not rows:
                raise WireError("bad_field", f"no row of a sample batch can be trained on: {exc}") from None
            policy_batch = collate(rows, instructions, self.policy_config, self.device)
        lr = self.lr_at(batch.inserted_total)
        for group in self.optimizer.param_groups:
            group["lr"] = lr
        self.model.train()
        with autocast(self.device):
            out = compute_loss(
                self.model,
                policy_batch,
                self.config.cursor_dropout,
                self.config.loss_balance,
                self.config.loss_weights,
            )
        self.optimizer.zero_grad(set_to_none=True)
        out.total.backward()
        norm = torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.config.grad_clip)
        self.optimizer.step()
        self.train_steps += 1
        self.samples += len(rows)
        acted = sum(t.policy_version for t in rows) / len(rows)
        return {
            **out.metrics(),
            "grad_norm": float(norm),
            "lr": lr,
            "policy_lag_versions": self.policy_version - acted,
            "skipped_rows": float(len(batch.transitions) - len(rows)),
        }

    def _trainable(self, row: Transition, instructions: Sequence[InstructionImage]) -> bool:
        try:
            collate([row], instructions, self.policy_config)
        except PolicyError:
            return False
        return True

    # -- publishing and checkpoints --------------------------------------------------------------

    @property
    def should_publish(self) -> bool:
        """Nothing published yet by this process, or a multiple of publish_every steps reached since."""
        if self._published_step is None:
            return True
        return self.train_steps % self.publish_every == 0 and self.train_steps != self._published_step

    def publish(self) -> int:
        """The version the current weights go out under (0 only for a fresh folder's first publication).

        The version is on disk before this returns, so a restart can never publish it again.
        """
        if self._published_step is not None or self._published_before:
            self.policy_version += 1
        self._published_step = self.train_steps
        record = {"policy_version": self.policy_version, "learner_run_id": self.learner_run_id}
        self.folder.mkdir(parents=True, exist_ok=True)
        write_atomic(self.folder / PUBLISHED, json.dumps(record).encode())
        return self.policy_version

    def weights(self) -> Weights:
        """The current weights, under the newest version, as they travel."""
        return to_weights(self.model, self.learner_run_id, self.policy_version)

    @property
    def should_checkpoint(self) -> bool:
        """A multiple of checkpoint_every steps reached and not saved yet."""
        return self.train_steps % self.checkpoint_every == 0 and self.train_steps != self._saved_step

    def save(self, counters: dict[str, int] | None = None, state: dict[str, Any] | None = None) -> None:
        """Write the checkpoint atomically: the model, optimiser, counters and torch RNG.

        Args:
            counters: the caller's counters besides train_steps, samples and policy_version.
            state: the caller's plain state (msgpack-able), given back in `restored["state"]`.
        """
        body = checkpoint.Body(
            kind=self.kind,
            preset=self.preset,
            train_config=self.config.as_dict(),
            policy_config=self.policy_config.as_dict(),
            model=self.model.state_dict(),
            optimizer=self.optimizer.state_dict(),
            counters={
                **(counters or {}),
                "train_steps": self.train_steps,
                "samples": self.samples,
                "policy_version": self.policy_version,
                **({} if self.placed_cut is None else {"lr_cut_placed": self.placed_cut}),
            },
            rng=torch.get_rng_state(),
        )
        checkpoint.save(self.folder, body, {"learner_run_id": self.learner_run_id, "state": state or {}})
        self._saved_step = self.train_steps

    def _restore(self) -> None:
        found = checkpoint.load(self.folder)
        body = found.body
        where = self.folder / checkpoint.WEIGHTS
        if body.kind != self.kind:
            raise checkpoint.CheckpointError(
                f"{where}: not a {self.kind} checkpoint (a {body.kind} one); "
                f"give the {self.kind} its own folder"
            )
        try:
            same = TrainConfig.from_dict(body.train_config) == self.config
        except TrainConfigError:  # a field this version does not know
            same = False
        if not same:
            raise checkpoint.CheckpointError(
                f"{where}: a checkpoint of another training config (preset {body.preset!r}, not "
                f"{self.preset!r} as asked); use another --dir or --out to start afresh"
            )
        self.model.load_state_dict(body.model)
        self.optimizer.load_state_dict(_fit_optimizer_state(body.optimizer, self.optimizer))
        self.train_steps = int(body.counters["train_steps"])
        self.samples = int(body.counters["samples"])
        self.policy_version = int(body.counters["policy_version"])
        if "lr_cut_placed" in body.counters:
            self.place_cut(int(body.counters["lr_cut_placed"]))
        torch.set_rng_state(body.rng)
        state = found.state or {}
        self.restored = {"counters": dict(body.counters), "state": state.get("state", {})}

    def _published_record(self) -> int:
        """The highest version the folder records as published (0 when none was)."""
        path = self.folder / PUBLISHED
        if not path.exists():
            return 0
        try:
            version = json.loads(path.read_text())["policy_version"]
        except (ValueError, KeyError, TypeError) as exc:
            raise checkpoint.CheckpointError(f"{path}: not a published-version record ({exc})") from None
        if not isinstance(version, int) or isinstance(version, bool) or version < 0:
            raise checkpoint.CheckpointError(f"{path}: policy_version {version!r} is not an integer >= 0")
        return version
