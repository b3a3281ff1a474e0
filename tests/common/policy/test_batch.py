"""observation_tensors and collate: wire transitions to what a learner feeds the losses, and bad inputs."""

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
from common.wire.images import compress_image
from common.wire.messages import Transition, TransitionBatch


def test_collate_stacks_observations_and_the_experts_action(transitions: list, wire: TransitionBatch) -> None:
    config = preset("tiny")
    batch = collate(wire.transitions, wire.instructions, config)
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


def test_images_stay_in_zero_one_and_the_empty_stack_is_zeros(
    transitions: list, wire: TransitionBatch
) -> None:
    batch = collate(wire.transitions, wire.instructions, preset("tiny"))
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


def test_collate_equals_the_steps_own_observations_and_labels(
    transitions: list, wire: TransitionBatch
) -> None:
    config = preset("tiny")
    batch = collate(wire.transitions, wire.instructions, config)
    expected = observation_tensors([obs for obs, _ in transitions], image_size=128, recolor=False)
    for name in ("image", "target_image", "phase"):
        assert torch.equal(getattr(batch.obs, name), getattr(expected, name)), name
    for row, (_, label) in enumerate(transitions):
        for name in ("mode", "rotation", "translation", "shape", "color", "button", "click", "release"):
            assert getattr(batch.expert, name)[row].tolist() == np.asarray(label.action[name]).tolist(), name
        assert torch.equal(batch.click_mask[row], torch.from_numpy(label.click_mask))
        assert torch.equal(batch.release_mask[row], torch.from_numpy(label.release_mask))


def test_each_instruction_image_is_decompressed_once(
    wire: TransitionBatch, monkeypatch: pytest.MonkeyPatch
) -> None:
    from common.policy import batch as module

    calls: list[int] = []
    real = module.decompress_image
    monkeypatch.setattr(module, "decompress_image", lambda data, shape: calls.append(1) or real(data, shape))
    collate(wire.transitions, wire.instructions, preset("tiny"))
    assert len(calls) == len(wire.transitions) + len(wire.instructions)


def test_an_empty_batch_is_refused() -> None:
    with pytest.raises(PolicyError, match="at least one"):
        collate([], [], preset("tiny"))
    with pytest.raises(PolicyError, match="at least one"):
        observation_tensors([], image_size=128, recolor=False)


def changed(wire: TransitionBatch, row: int, **changes: object) -> list[Transition]:
    rows = list(wire.transitions)
    rows[row] = replace(rows[row], **changes)
    return rows


def test_a_value_outside_its_head_is_refused(wire: TransitionBatch) -> None:
    row = next(i for i, t in enumerate(wire.transitions) if t.mode == Mode.INSERT)
    with pytest.raises(PolicyError, match=f"row {row}: color 6 is outside the head's 0..5"):
        collate(changed(wire, row, color=6), wire.instructions, preset("tiny"))


def test_an_empty_mask_where_the_mode_needs_a_pixel_is_refused(wire: TransitionBatch) -> None:
    row = next(i for i, t in enumerate(wire.transitions) if t.mode == Mode.DISASSEMBLE)
    empty = bytes(128 * 128 // 8)
    with pytest.raises(
        PolicyError, match=f"row {row}: disassemble needs a click pixel but its mask is empty"
    ):
        collate(changed(wire, row, click_mask=empty), wire.instructions, preset("tiny"))


def test_images_of_another_size_are_refused(wire: TransitionBatch) -> None:
    small = np.zeros((64, 64, 3), np.uint8)
    mask = bytes(64 * 64 // 8)
    row = changed(
        wire, 0, image_shape=(64, 64, 3), image=compress_image(small), click_mask=mask, release_mask=mask
    )
    with pytest.raises(
        PolicyError, match=r"row 0 .*: a \(64, 64, 3\) image, the model reads \(128, 128, 3\)"
    ):
        collate(row, wire.instructions, preset("tiny"))


def test_bad_frames_and_missing_instruction_images_name_the_row(wire: TransitionBatch) -> None:
    with pytest.raises(PolicyError, match="row 1 .*not a zstd frame"):
        collate(changed(wire, 1, image=b"junk"), wire.instructions, preset("tiny"))
    big = compress_image(np.zeros((256, 256, 3), np.uint8))
    with pytest.raises(PolicyError, match="row 1 .*claims 196608 bytes"):
        collate(changed(wire, 1, image=big), wire.instructions, preset("tiny"))
    row = next(i for i, t in enumerate(wire.transitions) if t.instruction)
    with pytest.raises(PolicyError, match=f"row {row} .*instruction image is not in the batch"):
        collate(wire.transitions, (), preset("tiny"))


def test_a_recolor_model_needs_every_rows_pair(wire: TransitionBatch) -> None:
    with pytest.raises(PolicyError, match="row 0: the model reads a recolor"):
        collate(wire.transitions, wire.instructions, preset("tiny", recolor=True))
    paired = [replace(t, recolor=(2, 4)) for t in wire.transitions]
    batch = collate(paired, wire.instructions, preset("tiny", recolor=True))
    assert batch.obs.recolor is not None and batch.obs.recolor[0].tolist() == [2, 4]


def test_to_moves_every_tensor(wire: TransitionBatch) -> None:
    batch = collate(wire.transitions[:2], wire.instructions, preset("tiny")).to("cpu")
    assert batch.obs.image.device.type == "cpu" and batch.expert.click.device.type == "cpu"
