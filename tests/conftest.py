"""Shared pytest setup: headless EGL, a seeded generator, and skipping `egl` tests where EGL is absent.

Tests that render are marked ``@pytest.mark.egl``. They run wherever an EGL context can be created
(these machines: Mesa llvmpipe, no GPU or X server needed) and are skipped, with the reason, only where
it cannot. Set ``INSTRUCTIONET_REQUIRE_EGL=1`` to make them fail there instead of skipping.

Deliberately absent here: the ``np.infty`` shim that pyrender 0.1.45 needs on numpy 2. The render
module must apply it itself, and the tests must see it do so.
"""

from __future__ import annotations

import os

# Before anything imports pyrender / PyOpenGL: they pick the platform at import time.
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import functools
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np
import pytest

if TYPE_CHECKING:
    from common.wire.messages import SampleBatch, TransitionBatch

REQUIRE_EGL_ENV = "INSTRUCTIONET_REQUIRE_EGL"


@pytest.fixture
def one_torch_thread() -> Iterator[None]:
    """One torch thread, restored after the test (modules that time or run the tiny models ask for it).

    On the shared 2-core machine more threads only make the tiny models slower (up to 10x on busy cores).
    """
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@dataclass(frozen=True)
class EglStatus:
    """Outcome of the EGL probe: true when available; ``reason`` says why not (or what worked)."""

    ok: bool
    reason: str

    def __bool__(self) -> bool:
        return self.ok


@functools.cache
def egl_available() -> EglStatus:
    """Try once per process to create an 8x8 pyrender OffscreenRenderer over EGL and render with it."""
    platform = os.environ.get("PYOPENGL_PLATFORM")
    if platform != "egl":
        return EglStatus(False, f"PYOPENGL_PLATFORM is {platform!r}, not 'egl'")
    try:
        import pyrender

        renderer = pyrender.OffscreenRenderer(8, 8)
    except Exception as exc:  # any failure here means no usable EGL: missing libs, no display, ...
        return EglStatus(False, f"cannot create an EGL context: {type(exc).__name__}: {exc}")
    try:
        scene = pyrender.Scene()
        scene.add(pyrender.PerspectiveCamera(yfov=1.0))
        renderer.render(scene)
    except Exception as exc:
        return EglStatus(False, f"EGL context created but rendering failed: {type(exc).__name__}: {exc}")
    finally:
        renderer.delete()
    return EglStatus(True, "EGL rendering works")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Skip tests marked ``egl`` when EGL is absent (probing only when such tests were collected)."""
    egl_items = [item for item in items if item.get_closest_marker("egl") is not None]
    if not egl_items or os.environ.get(REQUIRE_EGL_ENV) == "1":
        return  # with the variable set, pytest_runtest_setup fails them instead
    status = egl_available()
    if status:
        return
    skip = pytest.mark.skip(reason=f"needs EGL rendering: {status.reason}")
    for item in egl_items:
        item.add_marker(skip)


def pytest_runtest_setup(item: pytest.Item) -> None:
    """With ``INSTRUCTIONET_REQUIRE_EGL=1``, fail ``egl`` tests up front where EGL is absent."""
    if os.environ.get(REQUIRE_EGL_ENV) != "1" or item.get_closest_marker("egl") is None:
        return
    status = egl_available()
    if not status:
        pytest.fail(f"{REQUIRE_EGL_ENV}=1 but EGL is unavailable: {status.reason}", pytrace=False)


@pytest.fixture
def rng() -> np.random.Generator:
    """A fresh, seeded generator per test (seed 0), so tests are deterministic and independent."""
    return np.random.default_rng(0)


@pytest.fixture(scope="session")
def labelled_batch() -> TransitionBatch:
    """The expert's steps of two RC-2 episodes as one batch, acted by policy version 0."""
    from common.env.break_and_make import BreakAndMakeEnv
    from common.rollout.episode import run_episode
    from common.rollout.policy import ExpertPolicy
    from common.train.transitions import batch_from_steps
    from tests.fakes import FakeRenderer

    env = BreakAndMakeEnv(renderer=FakeRenderer(), dataset="rc-2", split="test")
    steps = [s for i in range(2) for s in run_episode(env, ExpertPolicy(), seed=i, index=i, episode_id=i)]
    env.close()
    return batch_from_steps("actor-test", 0, steps)


Sampler = Callable[..., "SampleBatch"]
"""sample(count, start=0, acted_by=0): a replay's SampleBatch of `labelled_batch` rows."""


@pytest.fixture(scope="session")
def sample(labelled_batch: TransitionBatch) -> Sampler:
    """Draws `count` of the transitions from `start` as a replay's SampleBatch, acted by `acted_by`."""

    def draw(count: int, start: int = 0, acted_by: int = 0) -> SampleBatch:
        from common.wire.messages import SampleBatch

        chosen = tuple(
            replace(t, policy_version=acted_by) for t in labelled_batch.transitions[start : start + count]
        )
        needed = {(t.episode_id, t.instruction) for t in chosen}
        images = tuple(i for i in labelled_batch.instructions if (i.episode_id, i.digest) in needed)
        held = len(labelled_batch.transitions)
        return SampleBatch(chosen, images, held, held)

    return draw
