"""The replay store: exact round trip, FIFO eviction, instruction images once per episode, uniform draws."""

from __future__ import annotations

from collections import Counter

import msgpack
import numpy as np
import pytest

from common.env.break_and_make import BreakAndMakeEnv
from common.env.spaces import Mode
from common.rollout.episode import Step, run_episode
from common.rollout.policy import ExpertPolicy
from common.train.replay import ReplayStore
from common.wire.convert import transition_from_step
from tests.fakes import FakeRenderer


@pytest.fixture(scope="module")
def episodes() -> list[list[Step]]:
    env = BreakAndMakeEnv(renderer=FakeRenderer(), dataset="rc-4", split="test", selective_modification=True)
    found = [list(run_episode(env, ExpertPolicy(), seed=i, index=i, episode_id=i)) for i in range(3)]
    env.close()
    return found


def _fill(store: ReplayStore, steps: list[Step], source: str = "") -> None:
    for step in steps:
        store.add(step, source=source)


def _key(observation: dict) -> bytes:  # type: ignore[type-arg]
    return observation["image"].tobytes() + observation["target_image"].tobytes()


def test_samples_return_exactly_what_was_stored(episodes: list[list[Step]]) -> None:
    store = ReplayStore(10_000)
    _fill(store, episodes[0])
    by_image = {_key(s.observation): s for s in episodes[0]}
    for observation, label in store.sample_pairs(50, np.random.default_rng(0)):
        step = by_image[_key(observation)]
        assert step.expert is not None
        assert observation["phase"] == step.observation["phase"]
        np.testing.assert_array_equal(observation["recolor"], step.observation["recolor"])
        np.testing.assert_array_equal(label.click_mask, step.expert.click_mask)
        np.testing.assert_array_equal(label.release_mask, step.expert.release_mask)
        for key in ("mode", "rotation", "translation", "shape", "color", "button"):
            assert label.action[key] == step.expert.action[key]
        np.testing.assert_array_equal(label.action["click"], step.expert.action["click"])
        assert label.kind == Mode(step.expert.action["mode"]).name.lower()


def test_instruction_images_are_stored_once_per_episode(episodes: list[list[Step]]) -> None:
    store = ReplayStore(10_000)
    for steps in episodes:
        _fill(store, steps)
    distinct = sum(
        len({s.observation["target_image"].tobytes() for s in steps if s.observation["target_image"].any()})
        for steps in episodes
    )
    assert store.instruction_images == distinct < len(store) / 2
    batch = store.sample(64, np.random.default_rng(3))
    needed = {(t.episode_id, t.instruction) for t in batch.transitions if t.instruction}
    assert {(i.episode_id, i.digest) for i in batch.instructions} == needed  # each image once per batch


def test_sources_keep_equal_episode_ids_apart(episodes: list[list[Step]]) -> None:
    store = ReplayStore(10_000)
    _fill(store, episodes[0], source="actor-a")
    _fill(store, episodes[0], source="actor-b")
    assert store.instruction_images == 2 * _images_of(episodes[0])


def _images_of(steps: list[Step]) -> int:
    store = ReplayStore(10_000)
    _fill(store, steps)
    return store.instruction_images


def test_fifo_eviction_drops_the_oldest_and_their_instruction_images(episodes: list[list[Step]]) -> None:
    first, second = episodes[0], episodes[1]
    store = ReplayStore(len(second))
    _fill(store, first)
    _fill(store, second)  # exactly fills the store with the second episode
    assert len(store) == len(second) and store.inserted == len(first) + len(second)
    batch = store.sample(200, np.random.default_rng(1))
    assert {t.episode_id for t in batch.transitions} == {1}
    assert store.instruction_images == _images_of(second)  # the first episode's images are gone


def test_sampling_is_uniform(episodes: list[list[Step]]) -> None:
    steps = episodes[0][:8]
    store = ReplayStore(8)
    _fill(store, steps)
    counts = Counter(t.index for t in store.sample(8000, np.random.default_rng(2)).transitions)
    assert set(counts) == {s.index for s in steps}
    assert max(counts.values()) / min(counts.values()) < 1.25


def test_bad_input_is_refused_and_nothing_is_stored(episodes: list[list[Step]]) -> None:
    store = ReplayStore(4)
    needs_image = next(s for s in episodes[0] if s.observation["target_image"].any())
    transition, _ = transition_from_step(needs_image)
    with pytest.raises(ValueError, match="never sent"):
        store.insert(transition, None)
    assert len(store) == 0 and store.inserted == 0
    with pytest.raises(ValueError, match="empty"):
        store.sample(1, np.random.default_rng(0))
    with pytest.raises(ValueError, match="capacity"):
        ReplayStore(0)


def test_state_round_trip_through_msgpack(episodes: list[list[Step]]) -> None:
    store = ReplayStore(30)
    for steps in episodes:
        _fill(store, steps)
    blob = msgpack.packb(store.state(), use_bin_type=True)
    again = ReplayStore.from_state(msgpack.unpackb(blob, raw=False, strict_map_key=False))
    assert len(again) == len(store) and again.inserted == store.inserted
    assert again.instruction_images == store.instruction_images
    a = store.sample_pairs(40, np.random.default_rng(5))
    b = again.sample_pairs(40, np.random.default_rng(5))
    for (obs_a, label_a), (obs_b, label_b) in zip(a, b, strict=True):
        np.testing.assert_array_equal(obs_a["image"], obs_b["image"])
        np.testing.assert_array_equal(obs_a["target_image"], obs_b["target_image"])
        np.testing.assert_array_equal(label_a.click_mask, label_b.click_mask)
        assert label_a.action["mode"] == label_b.action["mode"]
    _fill(again, episodes[0][:3])  # and it goes on evicting in order
    assert len(again) == 30
