"""The replay store: exact round trip, FIFO eviction, instruction images once per episode, uniform draws."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from common.env.break_and_make import BreakAndMakeEnv
from common.env.spaces import Mode, blank_action
from common.expert.state import ExpertLabel
from common.rollout.episode import Step, run_episode
from common.rollout.policy import ExpertPolicy
from common.train.replay import ReplayStore
from tests.fakes import FakeRenderer


@pytest.fixture(scope="module")
def episodes() -> list[list[Step]]:
    env = BreakAndMakeEnv(renderer=FakeRenderer(), dataset="rc-4", split="test", selective_modification=True)
    found = [list(run_episode(env, ExpertPolicy(), seed=i, index=i, episode_id=i)) for i in range(3)]
    env.close()
    return found


def _fill(store: ReplayStore, steps: list[Step]) -> None:
    for step in steps:
        assert step.expert is not None
        store.add(step.episode_id, step.observation, step.expert, step.policy_version)


def test_samples_return_exactly_what_was_stored(episodes: list[list[Step]]) -> None:
    store = ReplayStore(10_000)
    _fill(store, episodes[0])
    by_image = {
        s.observation["image"].tobytes() + s.observation["target_image"].tobytes(): s for s in episodes[0]
    }
    for sample in store.sample(50, np.random.default_rng(0)):
        step = by_image[sample.observation["image"].tobytes() + sample.observation["target_image"].tobytes()]
        assert step.expert is not None
        assert sample.observation["phase"] == step.observation["phase"]
        np.testing.assert_array_equal(sample.observation["recolor"], step.observation["recolor"])
        np.testing.assert_array_equal(sample.label.click_mask, step.expert.click_mask)
        np.testing.assert_array_equal(sample.label.release_mask, step.expert.release_mask)
        for key in ("mode", "rotation", "translation", "shape", "color", "button"):
            assert sample.label.action[key] == step.expert.action[key]
        np.testing.assert_array_equal(sample.label.action["click"], step.expert.action["click"])
        assert sample.label.kind == Mode(step.expert.action["mode"]).name.lower()


def test_instruction_images_are_stored_once_per_episode(episodes: list[list[Step]]) -> None:
    store = ReplayStore(10_000)
    for steps in episodes:
        _fill(store, steps)
    distinct = sum(
        len({s.observation["target_image"].tobytes() for s in steps if s.observation["target_image"].any()})
        for steps in episodes
    )
    assert store.instruction_images == distinct < len(store) / 2


def test_fifo_eviction_drops_the_oldest_and_their_instruction_images(episodes: list[list[Step]]) -> None:
    first, second = episodes[0], episodes[1]
    store = ReplayStore(len(second))
    _fill(store, first)
    _fill(store, second)  # exactly fills the store with the second episode
    assert len(store) == len(second) and store.inserted == len(first) + len(second)
    images = {s.observation["image"].tobytes() for s in second}
    assert all(
        s.observation["image"].tobytes() in images for s in store.sample(200, np.random.default_rng(1))
    )
    assert all(episode == 1 for episode, _ in store._instructions)  # the first episode's images are gone


def test_sampling_is_uniform() -> None:
    store = ReplayStore(8, image_shape=(4, 4, 3))
    mask = np.zeros((4, 4), bool)
    for i in range(8):
        image = np.full((4, 4, 3), i, np.uint8)
        label = ExpertLabel(True, "push", blank_action(Mode.PUSH), mask, mask)
        store.add(0, {"image": image, "target_image": np.zeros_like(image), "phase": 0}, label)
    counts = Counter(
        int(s.observation["image"][0, 0, 0]) for s in store.sample(8000, np.random.default_rng(2))
    )
    assert set(counts) == set(range(8))
    assert max(counts.values()) / min(counts.values()) < 1.25


def test_bad_input_is_refused_and_nothing_is_stored() -> None:
    store = ReplayStore(4, image_shape=(4, 4, 3))
    mask = np.zeros((4, 4), bool)
    image = np.zeros((4, 4, 3), np.uint8)
    with pytest.raises(ValueError, match="valid expert labels"):
        store.add(
            0,
            {"image": image, "target_image": image, "phase": 0},
            ExpertLabel(False, "terminate", {}, mask, mask),
        )
    with pytest.raises(ValueError, match="image shape"):
        label = ExpertLabel(True, "push", blank_action(Mode.PUSH), mask, mask)
        store.add(0, {"image": np.zeros((8, 8, 3), np.uint8), "target_image": image, "phase": 0}, label)
    assert len(store) == 0 and store.inserted == 0
    with pytest.raises(ValueError, match="empty"):
        store.sample(1, np.random.default_rng(0))
    with pytest.raises(ValueError, match="capacity"):
        ReplayStore(0)


def test_state_round_trip_through_msgpack(episodes: list[list[Step]]) -> None:
    import msgpack

    store = ReplayStore(30)
    for steps in episodes:
        _fill(store, steps)
    blob = msgpack.packb(store.state(), use_bin_type=True)
    again = ReplayStore.from_state(msgpack.unpackb(blob, raw=False, strict_map_key=False))
    assert len(again) == len(store) and again.inserted == store.inserted
    assert again.instruction_images == store.instruction_images
    a, b = store.sample(40, np.random.default_rng(5)), again.sample(40, np.random.default_rng(5))
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x.observation["image"], y.observation["image"])
        np.testing.assert_array_equal(x.observation["target_image"], y.observation["target_image"])
        np.testing.assert_array_equal(x.label.click_mask, y.label.click_mask)
        assert x.label.action["mode"] == y.label.action["mode"]
    _fill(again, episodes[0][:3])  # and it goes on evicting in order
    assert len(again) == 30
