"""Steps -> a TransitionBatch on the wire -> the same collated training batch as the steps themselves."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from common.env.break_and_make import BreakAndMakeEnv
from common.policy.batch import collate
from common.policy.config import preset
from common.rollout.episode import Step, run_episode
from common.rollout.policy import ExpertPolicy
from common.wire import codec
from common.wire.convert import (
    batch_from_steps,
    compress_image,
    decompress_image,
    instruction_digest,
    training_pair,
    training_pairs,
    transition_from_step,
)
from common.wire.messages import SampleBatch, TransitionBatch
from tests.fakes import FakeRenderer


@pytest.fixture(scope="module")
def steps() -> list[Step]:
    env = BreakAndMakeEnv(renderer=FakeRenderer(), dataset="rc-2", split="test", selective_modification=True)
    found = [
        s for seed in (0, 1) for s in run_episode(env, ExpertPolicy(), seed=seed, index=seed, episode_id=seed)
    ]
    env.close()
    return found


def test_a_batch_round_trips_to_the_steps_observations_and_labels(steps: list[Step]) -> None:
    batch = codec.decode(codec.encode(batch_from_steps("actor-1", 5, steps)), TransitionBatch)
    assert (batch.actor_run_id, batch.seq, len(batch.transitions)) == ("actor-1", 5, len(steps))
    distinct = {
        (s.episode_id, s.observation["target_image"].tobytes())
        for s in steps
        if s.observation["target_image"].any()
    }
    assert len(batch.instructions) == len(distinct)
    for step, (observation, label), wire in zip(steps, training_pairs(batch), batch.transitions, strict=True):
        assert step.expert is not None
        for key in ("image", "target_image"):
            assert observation[key].dtype == np.uint8 and np.array_equal(
                observation[key], step.observation[key]
            )
        assert observation["phase"] == int(step.observation["phase"])
        assert np.array_equal(observation["recolor"], step.observation["recolor"])
        assert np.array_equal(label.click_mask, step.expert.click_mask)
        assert np.array_equal(label.release_mask, step.expert.release_mask)
        for key, value in step.expert.action.items():
            assert np.array_equal(label.action[key], value), key
        assert label.valid
        assert (wire.episode_id, wire.index, wire.policy_version) == (
            step.episode_id,
            step.index,
            step.policy_version,
        )
        assert (wire.reward, wire.last) == (step.reward, step.last)


def test_the_wire_pairs_collate_to_the_same_batch(steps: list[Step]) -> None:
    config = preset("tiny", recolor=True)
    originals = [(s.observation, s.expert) for s in steps[:8]]
    wire = training_pairs(batch_from_steps("actor-1", 0, steps[:8]))
    a, b = collate(originals, config), collate(wire, config)  # type: ignore[arg-type]
    for name in ("image", "target_image", "phase", "recolor"):
        assert torch.equal(getattr(a.obs, name), getattr(b.obs, name)), name
    for field in dataclasses.fields(a.expert):
        assert torch.equal(getattr(a.expert, field.name), getattr(b.expert, field.name)), field.name
    assert torch.equal(a.click_mask, b.click_mask) and torch.equal(a.release_mask, b.release_mask)


def test_a_sample_batch_converts_like_a_transition_batch(steps: list[Step]) -> None:
    sent = batch_from_steps("actor-1", 0, steps[:4])
    sample = SampleBatch(sent.transitions, sent.instructions, 10, 20)
    for (o1, l1), (o2, l2) in zip(training_pairs(sent), training_pairs(sample), strict=True):
        assert np.array_equal(o1["image"], o2["image"]) and np.array_equal(l1.click_mask, l2.click_mask)


def test_the_empty_stack_sends_no_instruction_image(steps: list[Step]) -> None:
    blank = {**steps[0].observation, "target_image": np.zeros_like(steps[0].observation["target_image"])}
    transition, image = transition_from_step(dataclasses.replace(steps[0], observation=blank))
    assert transition.instruction == b"" and image is None
    observation, _ = training_pair(transition, {})
    assert np.array_equal(observation["target_image"], blank["target_image"])


def test_digests_match_the_replay_stores() -> None:
    image = np.zeros((4, 4, 3), np.uint8)
    assert instruction_digest(image) == b""
    image[1, 2, 0] = 9
    assert len(instruction_digest(image)) == 16 and instruction_digest(image) != instruction_digest(image * 2)


def test_a_step_without_a_valid_label_is_refused(steps: list[Step]) -> None:
    with pytest.raises(ValueError, match="no valid expert label"):
        transition_from_step(dataclasses.replace(steps[0], expert=None))
    assert steps[0].expert is not None
    invalid = dataclasses.replace(steps[0].expert, valid=False)
    with pytest.raises(ValueError, match="no valid expert label"):
        transition_from_step(dataclasses.replace(steps[0], expert=invalid))


def test_a_missing_instruction_image_or_a_bad_frame_is_an_error(steps: list[Step]) -> None:
    with_target = next(s for s in steps if s.observation["target_image"].any())
    transition, image = transition_from_step(with_target)
    assert image is not None
    with pytest.raises(ValueError, match="no instruction image"):
        training_pair(transition, {})
    with pytest.raises(ValueError, match="not a zstd frame"):
        training_pair(
            dataclasses.replace(transition, image=b"junk"), {(image.episode_id, image.digest): image}
        )
    with pytest.raises(ValueError, match="decompressed to"):
        decompress_image(compress_image(np.zeros((2, 2, 3), np.uint8)), (4, 4, 3))
