"""EpisodeLogWriter: episodes into one MCAP file that Foxglove opens; log_episodes records a policy's."""

from __future__ import annotations

import dataclasses
import os
import uuid
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import IO, Any

from mcap.writer import CompressionType, Writer

from common.env.break_and_make import BreakAndMakeEnv
from common.env.config import EnvConfig
from common.env.spaces import Mode
from common.metrics.scores import Scores
from common.render.protocol import SceneRenderer
from common.rollout.episode import EpisodeRun, Step
from common.rollout.policy import Policy
from common.telemetry import channels, mcap_crc
from common.telemetry.codec import compressed_image, dumps, encode_action, encode_label

RESERVED_RUN_KEYS = ("episodes", "scene_ids")
"""Run metadata the writer fills in itself at close()."""


def _metadata(values: Mapping[str, Any]) -> dict[str, str]:
    """MCAP metadata holds strings only: every value is stored as its JSON text, so types survive."""
    return {str(key): dumps(value).decode() for key, value in values.items()}


def action_name(action: Mapping[str, Any]) -> str:
    """The mode's name of an action ("assemble"), or "mode=X" for a mode the env does not know."""
    value: Any = action.get("mode")
    try:
        return Mode(value).name.lower()
    except (TypeError, ValueError):
        return f"mode={value!r}"


def _temporary(path: Path, pid: int | str) -> Path:
    """Where process `pid` writes `path` until close(): `.<name>.<pid>.tmp` beside it (or a glob)."""
    return path.with_name(f".{path.name}.{pid}.tmp")


def remove_abandoned(folder: str | Path) -> list[Path]:
    """Delete the temporary files that writers killed before close() left in `folder`; their paths.

    One whose process is still alive is being written and stays.
    """
    removed = []
    for path in sorted(Path(folder).glob(_temporary(Path("*.mcap"), "*").name)):
        pid = path.name.rsplit(".", 2)[-2]
        if pid.isdigit() and not _alive(int(pid)):
            path.unlink(missing_ok=True)
            removed.append(path)
    return removed


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process: alive
        pass
    return True


class EpisodeLogWriter:
    """Writes episodes (Step records) into one MCAP file, atomically.

    The file is written under a temporary name in the same folder and renamed by close(), so a crash
    never leaves a truncated log under the final name (`remove_abandoned` clears what a kill left).
    Use it as a context manager: an exception in the block discards the temporary file instead.

    Args:
        path: the .mcap file to create (replaced if it exists).
        metadata: the run's metadata (run_id, policy_version, seed, config, dataset, ...); values must
            be JSON-serialisable. A run_id is generated when missing; episodes and scene_ids are
            filled in at close().
    """

    def __init__(self, path: str | Path, metadata: Mapping[str, Any] | None = None) -> None:
        self.path = Path(path)
        given = dict(metadata or {})
        reserved = [key for key in RESERVED_RUN_KEYS if key in given]
        if reserved:
            raise ValueError(f"run metadata keys {reserved} are filled in by the writer")
        self.run = {"run_id": uuid.uuid4().hex[:12], **given}
        dumps(self.run)  # refuse metadata that is not JSON now rather than at close()
        self._episodes: list[int] = []
        self._scene_ids: list[int] = []
        self._clock = 0
        self._sequence = 0
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = _temporary(self.path, os.getpid())
        self._file: IO[bytes] | None = open(self._tmp, "wb")  # noqa: SIM115 (closed by close/abort)
        self._writer = Writer(self._file, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="instructionet")
        self._channels: dict[str, int] = {}
        self._pending: list[tuple[int, int, bytes]] = []
        for spec in channels.CHANNELS:
            schema_id = self._writer.register_schema(
                name=spec.schema_name, encoding="jsonschema", data=dumps(spec.schema)
            )
            self._channels[spec.topic] = self._writer.register_channel(
                topic=spec.topic, message_encoding="json", schema_id=schema_id
            )
        self._writer.add_metadata(
            channels.FORMAT_RECORD, _metadata({"format": channels.FORMAT, "version": channels.FORMAT_VERSION})
        )

    def _add(self, spec: channels.ChannelSpec, time_ns: int, message: Mapping[str, Any]) -> None:
        """Encode a message of the episode being written; write_episode writes them once all encode."""
        self._pending.append((self._channels[spec.topic], time_ns, dumps(message)))

    def write_episode(
        self,
        steps: Sequence[Step],
        *,
        episode_index: int,
        seed: int,
        scene_index: int,
        dataset: str,
        env_options: Mapping[str, Any] | None = None,
        split: str = "test",
        final_observation: Mapping[str, Any] | None = None,
        scores: Scores | None = None,
    ) -> None:
        """Append one episode: per step its images, action, label and result; then its scores.

        Args:
            steps: the episode's steps, in order (index 0 first); the last carries the scores.
            episode_index: the episode's id in this file (unique).
            seed, scene_index: what the env was reset with (`reset(seed=seed, options={"index": ...})`).
            dataset, split, env_options: the env's options; with seed, scene index and the actions,
                what `episode replay` rebuilds the episode from.
            final_observation: the observation after the last step, logged as the last frame.
            scores: the final scores; needed only for an episode without steps (the expert gave up on
                its first state), otherwise the last step's.
        """
        if self._file is None:
            raise ValueError("the writer is closed")
        if episode_index in self._episodes:
            raise ValueError(f"episode {episode_index} is already in {self.path}")
        if [s.index for s in steps] != list(range(len(steps))):
            raise ValueError("steps must be one episode's, in order from index 0")
        final = steps[-1].scores if steps else scores
        if final is None:
            raise ValueError("no scores: the last step carries none (the episode has not ended)")
        options = {"dataset": dataset, "split": split, **(env_options or {})}
        config = dataclasses.asdict(EnvConfig(**options))  # refuses unknown options while they can be fixed
        # An episode that fails to encode (an action field that is not JSON) writes nothing, so the
        # file stays whole and the next episode can still be written.
        self._pending = []
        start = self._clock
        for step in steps:
            time_ns = start + step.index * channels.STEP_NS
            self._images(step.observation, time_ns)
            self._add(
                channels.ACTION,
                time_ns,
                {
                    "episode": episode_index,
                    "step": step.index,
                    "name": action_name(step.action),
                    "action": encode_action(step.action),
                },
            )
            label: dict[str, Any] = {"episode": episode_index, "step": step.index, "labelled": False}
            if step.expert is not None:
                label.update(labelled=True, label=encode_label(step.expert))
            self._add(channels.LABEL, time_ns, label)
            info = step.info
            self._add(
                channels.STEP,
                time_ns,
                {
                    "episode": episode_index,
                    "step": step.index,
                    "reward": step.reward,
                    "terminated": step.terminated,
                    "truncated": step.truncated,
                    "gave_up": step.gave_up,
                    "ok": bool(info["ok"]),
                    "code": str(info["code"]),
                    "reason": str(info["reason"]),
                    "mode": info["mode"] or "",
                    "phase": int(info["phase"]),
                    "stack_size": int(info["stack_size"]),
                    "policy_version": step.policy_version,
                    "expert_seconds": step.expert_seconds,
                },
            )
        end_ns = start + len(steps) * channels.STEP_NS
        if final_observation is not None:
            self._images(final_observation, end_ns)
        last = steps[-1] if steps else None
        ending = {
            "terminated": bool(last and last.terminated),
            "truncated": bool(last and last.truncated),
            "gave_up": last.gave_up if last else True,
        }
        self._add(
            channels.SCORES,
            end_ns,
            {"episode": episode_index, "steps": len(steps), **final.as_dict(), **ending},
        )
        for channel_id, time_ns, data in self._pending:
            self._writer.add_message(
                channel_id=channel_id,
                log_time=time_ns,
                publish_time=time_ns,
                sequence=self._sequence,
                data=data,
            )
            self._sequence += 1
        self._pending = []
        self._writer.add_metadata(
            channels.EPISODE_RECORD,
            _metadata(
                {
                    "episode_index": episode_index,
                    "seed": seed,
                    "scene_index": scene_index,
                    "env": config,
                    "steps": len(steps),
                    "frames": len(steps) + (final_observation is not None),
                    "scores": final.as_dict(),
                    **ending,
                    "policy_version": last.policy_version if last else None,
                    "start_ns": start,
                    "end_ns": end_ns + 1,
                }
            ),
        )
        self._episodes.append(episode_index)
        self._scene_ids.append(scene_index)
        self._clock = end_ns + channels.STEP_NS + channels.EPISODE_GAP_NS

    def _images(self, observation: Mapping[str, Any], time_ns: int) -> None:
        self._add(
            channels.OBSERVATION, time_ns, compressed_image(observation["image"], time_ns, "observation")
        )
        self._add(channels.TARGET, time_ns, compressed_image(observation["target_image"], time_ns, "target"))

    def close(self) -> None:
        """Finish the file (run metadata, summary, index) and move it to its final name."""
        if self._file is None:
            return
        self._writer.add_metadata(
            channels.RUN_RECORD,
            _metadata({**self.run, "episodes": len(self._episodes), "scene_ids": self._scene_ids}),
        )
        self._writer.finish()
        self._file.close()
        self._file = None
        mcap_crc.seal(self._tmp)  # the data-section CRC the mcap writer leaves 0
        with open(self._tmp, "rb+") as handle:
            os.fsync(handle.fileno())
        os.replace(self._tmp, self.path)

    def abort(self) -> None:
        """Discard the file being written; the final name is left as it was."""
        if self._file is None:
            return
        self._file.close()
        self._file = None
        self._tmp.unlink(missing_ok=True)

    def __enter__(self) -> EpisodeLogWriter:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, value: BaseException | None, traceback: TracebackType | None
    ) -> None:
        if kind is None:
            self.close()
        else:
            self.abort()


def log_episodes(
    path: str | Path,
    policy: Policy,
    *,
    dataset: str,
    episodes: int,
    seed0: int = 0,
    env_options: Mapping[str, Any] | None = None,
    metadata: Mapping[str, Any] | None = None,
    renderer: SceneRenderer | None = None,
    label: bool = True,
    stop_on_give_up: bool = True,
) -> Path:
    """Run `policy` on test episodes 0..episodes-1 (episode i: seed seed0 + i, scene i) into one log.

    `label` and `stop_on_give_up` are run_episode's (the expert labels each state; the episode ends
    where it gives up). The run metadata holds dataset, split, seed (seed0), policy_version and env
    (the options), then `metadata`, which may override them. Returns the path written.
    """
    options = dict(env_options or {})
    run = {
        "dataset": dataset,
        "split": "test",
        "seed": seed0,
        "policy_version": policy.version,
        "env": options,
        **(metadata or {}),
    }
    env = BreakAndMakeEnv(renderer=renderer, dataset=dataset, split="test", **options)
    try:
        with EpisodeLogWriter(path, run) as writer:
            for i in range(episodes):
                # EpisodeRun is run_episode's core; driving it here keeps the observation after the
                # last step, the final frame of the log.
                episode = EpisodeRun(
                    env, seed=seed0 + i, index=i, label=label, episode_id=i, stop_on_give_up=stop_on_give_up
                )
                steps = []
                while not episode.ended:
                    (action,) = policy.act([episode.input()], episode.rng)
                    steps.append(episode.advance(action, policy.version))
                writer.write_episode(
                    steps,
                    episode_index=i,
                    seed=seed0 + i,
                    scene_index=i,
                    dataset=dataset,
                    env_options=options,
                    final_observation=episode.observation,
                    scores=None if steps else env.scores(),
                )
    finally:
        env.close()
    return Path(path)
