"""The held-out probe: the policy's per-head accuracy on a fixed set of expert states of test scenes."""

from __future__ import annotations

import math
from collections.abc import Callable
from statistics import NormalDist

import torch

from common.env.break_and_make import BreakAndMakeEnv
from common.policy.batch import collate
from common.policy.losses import compute_loss
from common.policy.network import HEADS, InstructioNet
from common.render.protocol import SceneRenderer
from common.rollout.episode import Step, run_episode
from common.rollout.policy import ExpertPolicy
from common.train.config import TrainConfig, TrainConfigError
from common.train.transitions import batch_from_steps
from common.wire.messages import TransitionBatch

CHUNK = 64
"""States per forward pass (the learner's batch size)."""


class HeldOutProbe:
    """Every state the expert visits on test scenes 0, 1, ... until `states` are held, labelled by it.

    The set is fixed for a run (episode i is reset with seed i), so its accuracies are comparable
    from epoch to epoch, and it never enters the replay: it measures generalisation to unseen scenes.

    Args:
        config: the run: its dataset and env options (test split, no training truncation).
        states: how many states to hold.
        renderer: the renderer of its env (default: the EGL renderer); tests pass a fake.

    Raises:
        TrainConfigError: a test split without scenes, or fewer than one state asked for.
    """

    def __init__(
        self, config: TrainConfig, states: int, renderer: Callable[[], SceneRenderer] | None = None
    ) -> None:
        if states < 1:
            raise TrainConfigError(f"the held-out probe needs at least one state, got {states}")
        env = BreakAndMakeEnv(
            renderer=None if renderer is None else renderer(),
            dataset=config.dataset,
            split="test",
            **config.env,
        )
        try:
            scenes = env.scenes.count("test")
            if scenes == 0:
                raise TrainConfigError(
                    f"the held-out probe needs test scenes; {config.dataset}'s test split is empty"
                )
            steps: list[Step] = []
            index = 0
            while len(steps) < states:
                steps += run_episode(env, ExpertPolicy(), seed=index, index=index % scenes, episode_id=index)
                index += 1
        finally:
            env.close()
        self.batch: TransitionBatch = batch_from_steps("heldout", 0, steps[:states])
        self.episodes = index

    def __len__(self) -> int:
        return len(self.batch.transitions)

    def measure(self, model: InstructioNet) -> dict[str, float]:
        """`heldout/loss`; `heldout/accuracy/<head>` and `heldout/rows/<head>` (eval mode).

        Each head that some held state reads has both: its accuracy, and how many held states read it.
        """
        rows = self.batch.transitions
        sums = {"loss": 0.0, **{head: 0.0 for head in HEADS}}
        counts = dict.fromkeys(HEADS, 0)
        device = next(model.parameters()).device
        was_training = model.training
        model.eval()
        with torch.no_grad():
            for start in range(0, len(rows), CHUNK):
                chunk = rows[start : start + CHUNK]
                out = compute_loss(model, collate(chunk, self.batch.instructions, model.config, device))
                sums["loss"] += float(out.total) * len(chunk)
                for head, accuracy in out.accuracy.items():
                    sums[head] += accuracy * out.counts[head]
                    counts[head] += out.counts[head]
        model.train(was_training)
        found = {"heldout/loss": sums["loss"] / len(rows)}
        found |= {f"heldout/accuracy/{head}": sums[head] / counts[head] for head in HEADS if counts[head]}
        found |= {f"heldout/rows/{head}": float(counts[head]) for head in HEADS if counts[head]}
        return found


def accuracy_interval(accuracy: float, rows: int, level: float = 0.95) -> tuple[float, float]:
    """Wilson's interval for an accuracy measured on `rows` states (exact at 0 and 1, unlike the normal's).

    The held states of one episode are not independent draws, so read it as a lower bound on the spread.

    Raises:
        ValueError: no rows, or an accuracy outside [0, 1].
    """
    if rows < 1 or not 0.0 <= accuracy <= 1.0:
        raise ValueError(f"an interval needs rows >= 1 and an accuracy in [0, 1], got {accuracy} on {rows}")
    z = NormalDist().inv_cdf(0.5 + level / 2)
    centre = (accuracy + z * z / (2 * rows)) / (1 + z * z / rows)
    half = z * math.sqrt(accuracy * (1 - accuracy) / rows + z * z / (4 * rows * rows)) / (1 + z * z / rows)
    return max(0.0, centre - half), min(1.0, centre + half)


def head_intervals(found: dict[str, float]) -> dict[str, dict[str, float]]:
    """Per head that `HeldOutProbe.measure` measured: its accuracy, Wilson's 95% interval and its rows."""
    table = {}
    for head in HEADS:
        if f"heldout/accuracy/{head}" in found:
            accuracy, rows = found[f"heldout/accuracy/{head}"], int(found[f"heldout/rows/{head}"])
            low, high = accuracy_interval(accuracy, rows)
            table[head] = {"accuracy": accuracy, "ci95_low": low, "ci95_high": high, "rows": float(rows)}
    return table
