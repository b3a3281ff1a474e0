"""The replay store: exact round trip, FIFO eviction, instruction images once per episode, weighted draws."""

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
from common.wire.labels import Mode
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


def test_mode_weights_draw_each_mode_in_proportion(episodes: list[list[Step]]) -> None:
    steps = [s for steps in episodes for s in steps]
    store = ReplayStore(len(steps), {Mode.INSERT: 4.0, Mode.ASSEMBLE: 2.0, Mode.PUSH: 1.0})
    assert store.mode_weights == {Mode.INSERT: 4.0, Mode.ASSEMBLE: 2.0}  # a weight of 1 is no weight
    _fill(store, steps)
    held = Counter(transition_from_step(s)[0].mode for s in steps)
    weight = {Mode.INSERT: 4.0, Mode.ASSEMBLE: 2.0}
    total = sum(n * weight.get(mode, 1.0) for mode, n in held.items())
    drawn = Counter(t.mode for t in store.sample(40_000, np.random.default_rng(4)).transitions)
    assert set(drawn) == set(held)  # every mode is still drawn
    for mode, n in held.items():
        expected = 40_000 * n * weight.get(mode, 1.0) / total
        assert abs(drawn[mode] - expected) < 5 * expected**0.5 + 1, (Mode(mode).name, drawn[mode], expected)


def test_mode_weights_follow_eviction_and_the_saved_state(episodes: list[list[Step]]) -> None:
    first, second = episodes[0], episodes[1]
    store = ReplayStore(len(second), {Mode.INSERT: 50.0})
    _fill(store, first)
    _fill(store, second)  # the first episode's slots, and their weights, are overwritten
    batch = store.sample(500, np.random.default_rng(6))
    assert {t.episode_id for t in batch.transitions} == {1}
    inserts = sum(transition_from_step(s)[0].mode == Mode.INSERT for s in second)
    share = sum(t.mode == Mode.INSERT for t in batch.transitions) / 500
    assert share > 50 * inserts / (50 * inserts + len(second) - inserts) - 0.1
    again = ReplayStore.from_state(store.state(), store.mode_weights)
    a, b = (s.sample(64, np.random.default_rng(7)).transitions for s in (store, again))
    assert [(t.episode_id, t.index) for t in a] == [(t.episode_id, t.index) for t in b]


def test_uniform_weights_keep_the_uniform_draws(episodes: list[list[Step]]) -> None:
    # All-ones weights are the uniform sampler itself: a run's samples do not depend on how it said so.
    store, ones = ReplayStore(30), ReplayStore(30, {Mode.INSERT: 1.0})
    for s in (store, ones):
        for steps in episodes:
            _fill(s, steps)
    a, b = (s.sample(64, np.random.default_rng(8)).transitions for s in (store, ones))
    assert [(t.episode_id, t.index) for t in a] == [(t.episode_id, t.index) for t in b]


@pytest.mark.parametrize("weight", [0.0, -1.0, float("inf"), float("nan")])
def test_bad_mode_weights_are_refused(weight: float) -> None:
    with pytest.raises(ValueError, match="mode weights"):
        ReplayStore(4, {Mode.INSERT: weight})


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
