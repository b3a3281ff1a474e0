"""Replay: re-simulate logged episodes from their seed, scene and actions and check they end the same."""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import Any

from common.env.break_and_make import BreakAndMakeEnv
from common.errors import EnvUsageError, EpisodeLogError
from common.render.protocol import SceneRenderer
from common.telemetry.mcap_reader import RecordedEpisode


@dataclass(frozen=True)
class ReplayResult:
    """One episode replayed: whether every step and the final scores matched, and the first difference."""

    episode_index: int
    steps: int
    scores: dict[str, float]
    difference: str = ""

    @property
    def reproduced(self) -> bool:
        """Every step's result and the final scores are the recorded ones."""
        return not self.difference


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) or isinstance(b, float):
        return (
            isinstance(a, (int, float)) and isinstance(b, (int, float)) and math.isclose(a, b, abs_tol=1e-9)
        )
    return bool(a == b)


def _differences(recorded: dict[str, Any], replayed: dict[str, Any]) -> str:
    wrong = [
        f"{key} {replayed[key]!r}, recorded {recorded.get(key)!r}"
        for key in replayed
        if not _same(recorded.get(key), replayed[key])
    ]
    return "; ".join(wrong)


def _replay(env: BreakAndMakeEnv, episode: RecordedEpisode) -> ReplayResult:
    entry = episode.entry
    env.reset(seed=entry.seed, options={"index": entry.scene_index})
    info: dict[str, Any] = {}
    for position, step in enumerate(episode.steps):
        try:
            _, reward, terminated, truncated, info = env.step(step.action)
        except EnvUsageError:
            return ReplayResult(
                entry.episode_index, position, {}, f"the episode ended before step {position}"
            )
        replayed = {
            "code": str(info["code"]),
            "reward": float(reward),
            "terminated": terminated,
            "truncated": truncated,
        }
        wrong = _differences(step.result, replayed)
        if wrong:
            return ReplayResult(entry.episode_index, position + 1, {}, f"step {position}: {wrong}")
    # An episode the expert gave up on ends without the env's own end; it is scored as the rollout did.
    scores = info.get("scores") or env.scores().as_dict()
    wrong = _differences(entry.scores, scores)
    difference = f"final scores: {wrong}" if wrong else ""
    return ReplayResult(entry.episode_index, len(episode.steps), scores, difference)


def replay_episodes(
    episodes: Iterable[RecordedEpisode], renderer: SceneRenderer | None = None
) -> Iterator[ReplayResult]:
    """Replay each episode in an env built from its recorded options (one env per distinct options).

    The snap maps, not the images, decide what clicks hit, so any renderer drawing the same snap maps
    (the EGL renderer, or a test's fake) reproduces the episode.
    """
    envs: dict[str, BreakAndMakeEnv] = {}
    try:
        for episode in episodes:
            key = json.dumps(episode.entry.env, sort_keys=True)
            if key not in envs:
                try:
                    envs[key] = BreakAndMakeEnv(renderer=renderer, **episode.entry.env)
                except (TypeError, ValueError) as exc:
                    raise EpisodeLogError(
                        f"episode {episode.entry.episode_index}: its env options cannot build an env: {exc}"
                    ) from None
            yield _replay(envs[key], episode)
    finally:
        for env in envs.values():
            env.close()
