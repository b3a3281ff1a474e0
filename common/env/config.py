"""EnvConfig: every option of the Break-and-Make env, validated once at construction."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class EnvConfig:
    """Options of `InstructioNet/BreakAndMake-v0` (pass them as gymnasium.make keyword arguments).

    Attributes:
        dataset: a generated dataset name (rc-2, rc-4, rc-8, rc-v); a path is still accepted here.
        dataset_path: a stored dataset (its JSON or directory); when set, `dataset` is not used.
        split: train, test or val.
        dataset_seed: seed of a generated dataset (the `data make --seed`), so scene i is the same.
        image_size: height and width of observations in pixels.
        max_steps: time limit (truncation).
        camera_motion: jiggle the camera every step (+-0.1 rad, +-10 LDU), the paper's ablation.
        selective_modification: rebuild with one colour replaced (paper section 4.6); the
            observation gains `recolor` = (from, to) palette indices.
        snap_maps: include pos_snaps / neg_snaps in observations (the cursor always uses them).
        assemblies: include assembly, target_assembly and initial_assembly (expert and evaluator).
        occlude_snaps: hide snaps behind brick bodies in the snap maps (LTRON does not).
        max_steps_without_instruction: truncate after this many steps without push or pop (LTRON: 12);
            None disables.
        max_steps_unchanged: truncate after this many steps without a scene change (LTRON training: 6);
            None disables.
        max_instances: instance limit (inserts fail beyond it) and assembly padding.
        max_edges: edge padding of assembly observations.
    """

    dataset: str = "rc-2"
    dataset_path: str | None = None
    split: str = "train"
    dataset_seed: int = 0
    image_size: int = 128
    max_steps: int = 512
    camera_motion: bool = False
    selective_modification: bool = False
    snap_maps: bool = False
    assemblies: bool = False
    occlude_snaps: bool = False
    max_steps_without_instruction: int | None = 12
    max_steps_unchanged: int | None = None
    max_instances: int = 128
    max_edges: int = 2048

    def __post_init__(self) -> None:
        if self.split not in ("train", "test", "val"):
            raise ValueError(f"split must be train, test or val, got {self.split!r}")
        if not 16 <= self.image_size <= 2048:
            raise ValueError(f"image_size must be in [16, 2048], got {self.image_size}")
        for name in ("max_steps", "max_instances", "max_edges"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        for name in ("max_steps_without_instruction", "max_steps_unchanged"):
            value = getattr(self, name)
            if value is not None and value < 1:
                raise ValueError(f"{name} must be >= 1 or None, got {value}")
