"""The policy a run trains: its config from the preset and the dataset, and a checkpoint's model."""

from __future__ import annotations

from pathlib import Path

from common.bricks.catalog import catalog
from common.env.config import EnvConfig
from common.env.scenes import open_scenes
from common.policy.config import PolicyConfig, preset
from common.policy.network import InstructioNet
from common.train import checkpoint
from common.train.config import TrainConfig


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


def load_policy(path: str | Path, device: str = "cpu") -> tuple[InstructioNet, TrainConfig, int]:
    """The model of a checkpoint of either kind (a `train` run's or a learner's folder), in eval mode.

    Returns the model, its training config and its policy version.

    Raises:
        CheckpointError: no readable checkpoint at `path`.
    """
    body = checkpoint.load(path, with_state=False).body
    model = InstructioNet(PolicyConfig(**body.policy_config)).to(device)
    model.load_state_dict(body.model)
    model.eval()
    return model, TrainConfig.from_dict(body.train_config), int(body.counters["policy_version"])
