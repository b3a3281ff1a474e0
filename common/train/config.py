"""TrainConfig: Algorithm 2's schedule, the optimiser and the env options, with the paper's presets."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

from common.errors import InstructioNetError
from common.policy.config import HEADS, LOSS_BALANCES
from common.wire.labels import by_mode


class TrainConfigError(InstructioNetError, ValueError):
    """An unknown training preset or field, or an invalid value."""


@dataclass(frozen=True)
class TrainConfig:
    """One online imitation-learning run (paper Algorithm 2 and section 4, Hyperparameters).

    Attributes:
        dataset: the env's dataset (rc-2, rc-4, rc-8, rc-v).
        policy: the policy preset (common.policy.config.PRESETS).
        policy_overrides: PolicyConfig fields replaced on the preset (cursor_loss, conditional, ...).
        total_frames: env steps of the whole run (paper: 2.6M on RC-2).
        steps_per_epoch: new env steps per epoch, N_steps/epoch (paper: 8K; RC-V 32K).
        samples_per_epoch: training samples per epoch, N_train/epoch x one sample (see docs/train.md
            for the two readings of the paper's "training steps").
        replay_size: replay capacity C in transitions (paper: 32K; RC-V 131K).
        alpha: the expert's share of acting (paper: 0.75; 1.0 is behaviour cloning).
        envs: env copies stepped together (paper: 32).
        batch_size: samples per gradient step (ltron-torch: 64).
        lr, betas, weight_decay, grad_clip: AdamW and clipping (paper: 5e-5, (0.9, 0.95), 0.1; 1.0).
        lr_cut_frames: frames after which lr becomes lr_after_cut (paper, RC-8 and RC-V: 15.8M -> 1e-5).
        lr_after_cut: the learning rate after the cut.
        lr_decay_frames: the cut is reached linearly over this many frames before `lr_cut_frames`
            (0: a step, the paper's); a decay in place of a step keeps the high rate's progress while
            the rate falls, where a step trades it for one drop in noise.
        lr_cut_budget_fraction: in a run with a wall-clock budget (`--minutes`), the cut falls at the
            first epoch that starts past this fraction of it, in place of `lr_cut_frames` (None: the
            cut is placed in frames only). Frames per hour swing with the machine; a share of the
            hour does not, so a slow hour still gets its low-rate epochs.
        env: BreakAndMakeEnv options (camera_motion, selective_modification, max_steps, ...).
        seed: seeds the pool, the sampling and the model's initialisation.
        eval_episodes: held-out test episodes `instructionet eval` runs by default.
        expert_warmup_frames: the first env steps of the run are acted by the expert alone (paper: the
            first 32K steps), whatever alpha says.
        truncate_unchanged: training episodes end after this many steps without a scene change
            (LTRON's training envs: 6; None: never); evaluation envs never do.
        cursor_dropout: dropout on the unnormalised cursor probabilities in the summed-probability
            loss (ltron-torch: 0.5); 0 turns it off.
        loss_balance: how the loss weighs the heads: "row" (the paper's: per row, the sum of its
            heads' losses, averaged over rows) or "head" (each head's mean over the rows that read
            it, summed: a head read on few rows weighs as much as the mode); `policy_loss`.
        mode_weight: the mode's term in the loss is multiplied by this (1: the paper's).
        head_weights: the other heads' terms multiplied likewise, by head name (e.g. {"release": 3.0};
            a head not named: 1, the paper's).
        replay_mode_weights: the replay draws a transition with probability proportional to the
            weight of its expert label's mode, by lower-case mode name (e.g. {"insert": 2.0}; a mode
            not named: 1; empty: uniform, the paper's). The one-process trainer's replay; the replay
            service takes `--mode-weights`.
        eval_sample: held-out evaluation samples every head (the paper), else takes the argmax.
        heldout_states: expert states of test scenes the held-out probe holds (0: no probe); its
            per-head accuracies are logged every epoch (the Trainer) or publication (the learner).
    """

    dataset: str = "rc-2"
    policy: str = "tiny"
    policy_overrides: dict[str, Any] = field(default_factory=dict)
    total_frames: int = 2_600_000
    steps_per_epoch: int = 8192
    samples_per_epoch: int = 16384
    replay_size: int = 32768
    alpha: float = 0.75
    envs: int = 32
    batch_size: int = 64
    lr: float = 5e-5
    betas: tuple[float, float] = (0.9, 0.95)
    weight_decay: float = 0.1
    grad_clip: float = 1.0
    lr_cut_frames: int | None = None
    lr_after_cut: float = 1e-5
    lr_decay_frames: int = 0
    lr_cut_budget_fraction: float | None = None
    env: dict[str, Any] = field(default_factory=dict)
    seed: int = 0
    eval_episodes: int = 100
    expert_warmup_frames: int = 0
    truncate_unchanged: int | None = None
    cursor_dropout: float = 0.0
    loss_balance: str = "row"
    mode_weight: float = 1.0
    head_weights: dict[str, float] = field(default_factory=dict)
    replay_mode_weights: dict[str, float] = field(default_factory=dict)
    eval_sample: bool = True
    heldout_states: int = 256

    def __post_init__(self) -> None:
        for name in (
            "total_frames",
            "steps_per_epoch",
            "samples_per_epoch",
            "replay_size",
            "envs",
            "batch_size",
        ):
            if getattr(self, name) < 1:
                raise TrainConfigError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not 0.0 <= self.alpha <= 1.0:
            raise TrainConfigError(f"alpha must be in [0, 1], got {self.alpha}")
        if self.lr <= 0 or self.lr_after_cut <= 0:
            raise TrainConfigError("learning rates must be > 0")
        if self.lr_decay_frames < 0:
            raise TrainConfigError(f"lr_decay_frames must be >= 0, got {self.lr_decay_frames}")
        if self.lr_decay_frames and self.lr_cut_frames is None:
            raise TrainConfigError("lr_decay_frames needs lr_cut_frames, the frame the decay ends at")
        if self.lr_cut_frames is not None and self.lr_decay_frames > self.lr_cut_frames:
            raise TrainConfigError(
                f"lr_decay_frames ({self.lr_decay_frames}) must not exceed "
                f"lr_cut_frames ({self.lr_cut_frames})"
            )
        fraction = self.lr_cut_budget_fraction
        if fraction is not None:
            if isinstance(fraction, bool) or not isinstance(fraction, (int, float)) or not 0 < fraction <= 1:
                raise TrainConfigError(f"lr_cut_budget_fraction must be in (0, 1] or None, got {fraction!r}")
            if self.lr_decay_frames:
                raise TrainConfigError(
                    "lr_decay_frames ramps to a cut placed in frames; lr_cut_budget_fraction places it in "
                    "time (set lr_cut_budget_fraction=null to ramp)"
                )
        if self.seed < 0:
            raise TrainConfigError(f"seed must be >= 0, got {self.seed}")
        if self.expert_warmup_frames < 0:
            raise TrainConfigError(f"expert_warmup_frames must be >= 0, got {self.expert_warmup_frames}")
        if self.heldout_states < 0:
            raise TrainConfigError(f"heldout_states must be >= 0, got {self.heldout_states}")
        if self.truncate_unchanged is not None and self.truncate_unchanged < 1:
            raise TrainConfigError(f"truncate_unchanged must be >= 1 or None, got {self.truncate_unchanged}")
        if not 0.0 <= self.cursor_dropout < 1.0:
            raise TrainConfigError(f"cursor_dropout must be in [0, 1), got {self.cursor_dropout}")
        if self.loss_balance not in LOSS_BALANCES:
            raise TrainConfigError(f"loss_balance must be one of {LOSS_BALANCES}, got {self.loss_balance!r}")
        if not self.mode_weight > 0:
            raise TrainConfigError(f"mode_weight must be > 0, got {self.mode_weight}")
        others = set(HEADS) - {"mode"}
        if not isinstance(self.head_weights, dict) or not set(self.head_weights) <= others:
            raise TrainConfigError(
                f"head_weights must map heads of {sorted(others)} to weights (the mode's is mode_weight), "
                f"got {self.head_weights!r}"
            )
        _check_weights("head_weights", self.head_weights)
        mode_weights = "replay_mode_weights must map modes of the action space to weights"
        if not isinstance(self.replay_mode_weights, dict):
            raise TrainConfigError(f"{mode_weights}: not a mapping: {self.replay_mode_weights!r}")
        try:  # by_mode checks the names, as the replay service reads them
            by_mode(self.replay_mode_weights)
        except ValueError as exc:
            raise TrainConfigError(f"{mode_weights}: {exc}") from None
        _check_weights("replay_mode_weights", self.replay_mode_weights)
        cursor_loss = str(self.policy_overrides.get("cursor_loss", "summed"))
        if self.cursor_dropout and cursor_loss != "summed":
            raise TrainConfigError(
                f"cursor_dropout applies to the summed-probability cursor loss, not {cursor_loss!r}"
            )

    @property
    def train_env(self) -> dict[str, Any]:
        """The env options of training envs: `env`, with the truncation of unchanged episodes."""
        if self.truncate_unchanged is None or "max_steps_unchanged" in self.env:
            return dict(self.env)
        return {**self.env, "max_steps_unchanged": self.truncate_unchanged}

    @property
    def loss_weights(self) -> dict[str, float]:
        """Each head's weight in the loss that differs from 1 (`policy_loss`'s `weights`)."""
        weights = {"mode": self.mode_weight, **self.head_weights}
        return {head: float(w) for head, w in weights.items() if w != 1}

    @property
    def replay_weights(self) -> dict[int, float]:
        """`replay_mode_weights` by `Mode` value (`ReplayStore`'s `mode_weights`)."""
        return by_mode(self.replay_mode_weights)

    @property
    def samples_per_insert(self) -> float:
        """Training samples drawn per new transition (the rate a replay service limits to)."""
        return self.samples_per_epoch / self.steps_per_epoch

    def as_dict(self) -> dict[str, Any]:
        """Plain JSON-able values."""
        found = asdict(self)
        found["betas"] = list(self.betas)
        return found

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> TrainConfig:
        """The config `as_dict` wrote."""
        unknown = sorted(set(values) - {f.name for f in fields(cls)})
        if unknown:
            raise TrainConfigError(f"unknown training config field(s) {unknown}")
        values = dict(values)
        if "betas" in values:
            values["betas"] = tuple(values["betas"])
        return cls(**values)


def _check_weights(name: str, weights: dict[str, Any]) -> None:
    """Every weight a finite number > 0 (a bool is not one)."""
    bad = {
        k: v
        for k, v in weights.items()
        if isinstance(v, bool) or not (isinstance(v, (int, float)) and 0 < v < float("inf"))
    }
    if bad:
        raise TrainConfigError(f"{name} must be finite numbers > 0, got {bad}")


def _paper(dataset: str, frames: int, steps: int, samples: int, replay: int, cut: int | None) -> TrainConfig:
    return TrainConfig(
        dataset=dataset,
        policy="paper",
        total_frames=frames,
        steps_per_epoch=steps,
        samples_per_epoch=samples,
        replay_size=replay,
        lr_cut_frames=cut,
        env={"max_steps": 2048} if dataset == "rc-v" else {},
        expert_warmup_frames=32768,
        truncate_unchanged=6,
        cursor_dropout=0.5,
    )


# lr 1e-3, cut to 1e-4 at 18,432 frames (about 85% of what an hour reaches on a 2-core CPU): against
# 3e-4 constant, rc2-cpu's hour went from F1a 0.373 to 0.478 (docs/train.md, "A higher learning rate").
# Under a budget the cut falls at 75% of it, where 18,432 frames fell in the two hours that reached
# F1a 0.55-0.60; a slow hour never reached those frames (docs/train.md, "The cut placed in time").
# The replay draws INSERT rows (colour) twice, ASSEMBLE rows (the release) three times and ROTATE rows
# twice as often as the rest: rc2-cpu's hour went from 0.478 to 0.605, colour from 0.87 to 0.95
# (docs/train.md, "Replay sampling by mode").
_CPU = TrainConfig(
    policy="tiny",
    envs=8,
    steps_per_epoch=512,
    replay_size=8192,
    eval_episodes=50,
    lr=1e-3,
    lr_cut_frames=18_432,
    lr_after_cut=1e-4,
    lr_cut_budget_fraction=0.75,
    replay_mode_weights={"insert": 2.0, "assemble": 3.0, "rotate": 2.0},
)

PRESETS: dict[str, TrainConfig] = {
    # The paper's table (section 4, Hyperparameters), one training sample per "training step".
    "rc2": _paper("rc-2", 2_600_000, 8192, 16384, 32768, None),
    "rc4": _paper("rc-4", 7_900_000, 8192, 16384, 32768, None),
    "rc8": _paper("rc-8", 19_700_000, 8192, 16384, 32768, 15_800_000),
    "rcv": _paper("rc-v", 19_700_000, 32768, 65536, 131072, 15_800_000),
    # CPU-sized runs: the tiny model, fewer envs, short epochs, more samples per insert (on a CPU the
    # learner, not the env, is the slow side, and a small replay is reused more).
    "rc2-cpu": replace(_CPU, dataset="rc-2", total_frames=200_000, samples_per_epoch=4096),
    "rc4-cpu": replace(_CPU, dataset="rc-4", total_frames=400_000, samples_per_epoch=4096),
}
# The paper's ablations, on RC-2 (table 3): each changes one thing of the rc2 preset.
PRESETS |= {
    "rc2-bc": replace(PRESETS["rc2"], alpha=1.0),
    # The probability dropout belongs to the summed-probability loss; the other cursor losses have none.
    "rc2-bce": replace(PRESETS["rc2"], policy_overrides={"cursor_loss": "bce"}, cursor_dropout=0.0),
    "rc2-mse": replace(PRESETS["rc2"], policy_overrides={"cursor_loss": "mse"}, cursor_dropout=0.0),
    "rc2-cut": replace(PRESETS["rc2"], policy_overrides={"conditional": False}),
    "rc2-selective": replace(
        PRESETS["rc2"], policy_overrides={"recolor": True}, env={"selective_modification": True}
    ),
    "rc2-camera": replace(PRESETS["rc2"], env={"camera_motion": True}),
    "rc2-cpu-bc": replace(PRESETS["rc2-cpu"], alpha=1.0),
}


def train_preset(name: str, **overrides: Any) -> TrainConfig:
    """The named preset with fields replaced.

    Raises:
        TrainConfigError: an unknown preset or field, or an invalid value.
    """
    if name not in PRESETS:
        raise TrainConfigError(f"unknown training preset {name!r}; presets: {', '.join(PRESETS)}")
    unknown = sorted(set(overrides) - {f.name for f in fields(TrainConfig)})
    if unknown:
        raise TrainConfigError(f"unknown training config field(s) {unknown}")
    return replace(PRESETS[name], **overrides)
