"""The replay store: exact round trip, FIFO eviction, instruction images once per episode, uniform draws."""

from __future__ import annotations

from collections import Counter

import msgpack
import numpy as np
import pytest

from common.env.break_and_make import BreakAndMakeEnv
from common.rollout.episode import Step, run_episode
from common.rollout.policy import ExpertPolicy
from common.train.replay import ReplayStore
from common.train.transitions import transition_from_step
from common.wire.images import decompress_image
from common.wire.messages import SampleBatch, Transition
from tests.fakes import FakeRenderer


@pytest.fixture(scope="module")
def episodes() -> list[list[Step]]:
    env = BreakAndMakeEnv(renderer=FakeRenderer(), dataset="rc-4", split="test", selective_modification=True)
    found = [list(run_episode(env, ExpertPolicy(), seed=i, index=i, episode_id=i)) for i in range(3)]
    env.close()
    return found


def _fill(store: ReplayStore, steps: list[Step], source: str = "") -> None:
    for step in steps:
        store.insert(*transition_from_step(step), source=source)


def _key(observation: dict) -> bytes:  # type: ignore[type-arg]
    return observation["image"].tobytes() + observation["target_image"].tobytes()


def _target(batch: SampleBatch, transition: Transition) -> np.ndarray:
    if not transition.instruction:
        return np.zeros(transition.image_shape, np.uint8)
    images = {(i.episode_id, i.digest): i for i in batch.instructions}
    found = images[(transition.episode_id, transition.instruction)]
    return decompress_image(found.image, transition.image_shape)


def test_samples_return_exactly_what_was_stored(episodes: list[list[Step]]) -> None:
    store = ReplayStore(10_000)
    _fill(store, episodes[0])
    by_index = {s.index: s for s in episodes[0]}
    batch = store.sample(50, np.random.default_rng(0))
    for transition in batch.transitions:
        step = by_index[transition.index]
        assert step.expert is not None
        sent, _ = transition_from_step(step)
        for name in ("image", "phase", "recolor", "click_mask", "release_mask", "click", "release", "mode"):
            assert getattr(transition, name) == getattr(sent, name), name
        np.testing.assert_array_equal(_target(batch, transition), step.observation["target_image"])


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
    a = store.sample(40, np.random.default_rng(5))
    b = again.sample(40, np.random.default_rng(5))
    for ta, tb in zip(a.transitions, b.transitions, strict=True):
        assert (ta.episode_id, ta.index, ta.image, ta.click_mask) == (
            tb.episode_id,
            tb.index,
            tb.image,
            tb.click_mask,
        )
        np.testing.assert_array_equal(_target(a, ta), _target(b, tb))
    _fill(again, episodes[0][:3])  # and it goes on evicting in order
    assert len(again) == 30
