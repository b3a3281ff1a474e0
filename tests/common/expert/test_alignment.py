"""After the expert's rebuild the final image equals the initial one, pixel for pixel (RC-k and RC-V)."""

from __future__ import annotations

import numpy as np
import pytest

from common.env.break_and_make import BreakAndMakeEnv
from common.rollout.episode import run_episode
from common.rollout.policy import ExpertPolicy

pytestmark = pytest.mark.egl


@pytest.mark.parametrize(
    "dataset, indices",
    [("rc-2", range(3)), ("rc-4", range(3)), ("rc-8", range(2)), ("rc-v", (0, 1))],
)
def test_the_rebuild_lines_up_with_the_original(dataset: str, indices: range) -> None:
    env = BreakAndMakeEnv(dataset=dataset, split="test", max_steps=2048)
    for index in indices:
        steps = list(run_episode(env, ExpertPolicy(), seed=index, index=index))
        assert steps[-1].terminated and steps[-1].scores is not None and steps[-1].scores.aed == 0.0
        initial = steps[0].observation["image"]
        final = env.state()
        # The rebuilt scene sits where the original stood (instance 1 at the identity, no turned
        # or lowered copy), so the final observation is the first one again.
        assert np.allclose(final.scene[1].pose, np.eye(4))
        np.testing.assert_array_equal(env.renderer.render(final.scene, final.camera).image, initial)
    env.close()
