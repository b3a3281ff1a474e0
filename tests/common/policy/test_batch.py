"""observation_tensors and collate: what a trainer feeds the losses, and the errors on bad inputs."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from common.env.spaces import Mode
from common.errors import PolicyError
from common.policy.batch import collate
from common.policy.config import preset
from common.policy.obs import observation_tensors


def test_collate_stacks_observations_and_the_experts_action(transitions: list) -> None:
    config = preset("tiny")
    batch = collate(transitions, config)
    observation, label = transitions[0]
    assert len(batch) == len(transitions)
    assert batch.obs.image.shape == (12, 3, 128, 128) and batch.obs.image.dtype == torch.float32
    np.testing.assert_allclose(
        batch.obs.image[0].permute(1, 2, 0).numpy() * 255, observation["image"], atol=1e-3
    )
    assert batch.obs.phase.tolist() == [int(obs["phase"]) for obs, _ in transitions]
    assert batch.expert.mode.tolist() == [int(lab.action["mode"]) for _, lab in transitions]
    assert batch.expert.click[0].tolist() == list(label.action["click"])
    assert torch.equal(batch.click_mask[0], torch.from_numpy(label.click_mask))
    assert batch.click_mask.dtype == torch.bool and batch.obs.recolor is None


def test_images_stay_in_zero_one_and_the_empty_stack_is_zeros(transitions: list) -> None:
    batch = collate(transitions, preset("tiny"))
    assert 0.0 <= batch.obs.image.min() and batch.obs.image.max() <= 1.0
    done = [i for i, (_, lab) in enumerate(transitions) if lab.action["mode"] == Mode.DONE]
    assert batch.obs.target_image[done].abs().sum() == 0.0  # the stack is empty when the expert says done


def test_recolor_is_read_when_the_config_asks() -> None:
    obs = {
        "image": np.zeros((128, 128, 3), np.uint8),
        "target_image": np.zeros((128, 128, 3), np.uint8),
        "phase": 1,
        "recolor": np.array([2, 4]),
    }
    tensors = observation_tensors([obs, obs], image_size=128, recolor=True)
    assert tensors.recolor is not None and tensors.recolor.tolist() == [[2, 4], [2, 4]]
    del obs["recolor"]
    with pytest.raises(PolicyError, match="'recolor'"):
        observation_tensors([obs], image_size=128, recolor=True)


@pytest.mark.parametrize(
    ("image", "message"),
    [
        (np.zeros((128, 128, 3), np.float32), "uint8"),
        (np.zeros((64, 64, 3), np.uint8), r"\(128, 128, 3\)"),
    ],
)
def test_bad_images_are_refused(image: np.ndarray, message: str) -> None:
    obs = {"image": image, "target_image": np.zeros((128, 128, 3), np.uint8), "phase": 0}
    with pytest.raises(PolicyError, match=message):
        observation_tensors([obs], image_size=128, recolor=False)


def test_an_empty_batch_is_refused() -> None:
    with pytest.raises(PolicyError, match="at least one"):
        collate([], preset("tiny"))
    with pytest.raises(PolicyError, match="at least one"):
        observation_tensors([], image_size=128, recolor=False)


def relabelled(transitions: list, row: int, **changes: object) -> list:
    observation, label = transitions[row]
    return [*transitions[:row], (observation, replace(label, **changes)), *transitions[row + 1 :]]


def test_a_terminate_label_cannot_supervise(transitions: list) -> None:
    with pytest.raises(PolicyError, match="label 1 is a 'terminate' label"):
        collate(relabelled(transitions, 1, valid=False, kind="terminate"), preset("tiny"))


def test_a_value_outside_its_head_is_refused(transitions: list) -> None:
    row = next(i for i, (_, lab) in enumerate(transitions) if lab.action["mode"] == Mode.INSERT)
    action = {**transitions[row][1].action, "color": 6}
    with pytest.raises(PolicyError, match=f"label {row}: color 6 is outside the head's 0..5"):
        collate(relabelled(transitions, row, action=action), preset("tiny"))


def test_an_empty_mask_where_the_mode_needs_a_pixel_is_refused(transitions: list) -> None:
    row = next(i for i, (_, lab) in enumerate(transitions) if lab.action["mode"] == Mode.DISASSEMBLE)
    empty = np.zeros((128, 128), bool)
    with pytest.raises(PolicyError, match="disassemble needs a click pixel but its mask is empty"):
        collate(relabelled(transitions, row, click_mask=empty), preset("tiny"))


def test_masks_of_another_size_are_refused(transitions: list) -> None:
    with pytest.raises(PolicyError, match="release_mask"):
        collate(relabelled(transitions, 0, release_mask=np.zeros((64, 64), bool)), preset("tiny"))


def test_to_moves_every_tensor(transitions: list) -> None:
    batch = collate(transitions[:2], preset("tiny")).to("cpu")
    assert batch.obs.image.device.type == "cpu" and batch.expert.click.device.type == "cpu"
