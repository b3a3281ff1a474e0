"""EpisodeLogReader: the episodes of an MCAP episode log, with their metadata, actions, labels and images."""

from __future__ import annotations

import json
import struct
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import zstandard
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.writer import MCAP0_MAGIC

from common.errors import EpisodeLogError
from common.telemetry import channels, mcap_crc
from common.telemetry.codec import decode_action, decode_image

_DAMAGE = (
    McapError,
    ValueError,
    KeyError,
    TypeError,
    IndexError,
    struct.error,
    EOFError,
    zstandard.ZstdError,
)
"""What a damaged or foreign file raises inside the mcap, JSON and PNG decoders (records of the wrong
shape included); each becomes an EpisodeLogError naming the file."""


@dataclass(frozen=True)
class EpisodeEntry:
    """An episode as its metadata record describes it (no messages read).

    Attributes:
        episode_index: the episode's id in the file.
        seed, scene_index: what the env was reset with.
        env: the env's full options (`EnvConfig` fields): `BreakAndMakeEnv(**env)` rebuilds it.
        steps: actions taken.
        frames: observation images logged (steps, plus one when the final observation was logged).
        scores: the env's final F1b, F1e, F1a, AED.
        terminated, truncated, gave_up: how the episode ended.
        policy_version: the version of the policy that acted (None for an episode without steps).
        start_ns, end_ns: the episode's log-time range [start, end).
    """

    episode_index: int
    seed: int
    scene_index: int
    env: dict[str, Any]
    steps: int
    frames: int
    scores: dict[str, float]
    terminated: bool
    truncated: bool
    gave_up: bool
    policy_version: int | None
    start_ns: int
    end_ns: int

    @property
    def ending(self) -> str:
        """How the episode ended: terminated, truncated or gave up."""
        return "terminated" if self.terminated else "truncated" if self.truncated else "gave up"


@dataclass(frozen=True)
class RecordedStep:
    """One step as logged: the action taken (as the env received it), the expert's label, the env's answer.

    Attributes:
        label: {"valid", "kind", "action", "reason"} of the expert's label, or None when unlabelled.
        result: the /step message: reward, terminated, truncated, gave_up, ok, code, reason, mode,
            phase, stack_size, policy_version, expert_seconds.
    """

    index: int
    action: dict[str, Any]
    name: str
    label: dict[str, Any] | None
    result: dict[str, Any]


@dataclass(frozen=True, eq=False)
class RecordedEpisode:
    """One episode read back: its entry, steps, observation and target images, and the final scores."""

    entry: EpisodeEntry
    steps: tuple[RecordedStep, ...]
    observations: tuple[np.ndarray, ...]
    targets: tuple[np.ndarray, ...]
    scores: dict[str, Any]


class EpisodeLogReader:
    """Opens an episode log written by EpisodeLogWriter and checks it is complete and ours.

    Raises EpisodeLogError for a missing file, one that is not MCAP, one that is truncated (no end,
    as a crashed writer would leave), corrupt (bad CRCs or records), not an InstructioNet episode log,
    or of another format version.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._check_ends()
        try:  # every CRC of the file, the Header's and the summary's included, before trusting any of it
            mcap_crc.verify(self.path)
        except _DAMAGE as exc:
            raise EpisodeLogError(
                f"{self.path}: corrupt (a CRC does not match): {type(exc).__name__}: {exc}"
            ) from None
        with self._reading("") as reader:
            if reader.get_summary() is None:
                raise EpisodeLogError(f"{self.path}: truncated or unfinished (no summary section)")
            found = [(m.name, m.metadata) for m in reader.iter_metadata()]
            if channels.FORMAT_RECORD not in (
                name for name, _ in found
            ):  # another's metadata need not be JSON
                raise EpisodeLogError(f"{self.path}: an MCAP file, but not an InstructioNet episode log")
            records = [(name, {k: json.loads(v) for k, v in values.items()}) for name, values in found]
        formats = [values for name, values in records if name == channels.FORMAT_RECORD]
        if formats[0].get("format") != channels.FORMAT:
            raise EpisodeLogError(f"{self.path}: an MCAP file, but not an InstructioNet episode log")
        if formats[0].get("version") != channels.FORMAT_VERSION:
            raise EpisodeLogError(
                f"{self.path}: episode log format version {formats[0].get('version')!r}; "
                f"this reader reads version {channels.FORMAT_VERSION}"
            )
        runs = [values for name, values in records if name == channels.RUN_RECORD]
        if len(runs) != 1:
            raise EpisodeLogError(f"{self.path}: {len(runs)} run metadata records, expected 1")
        self.run: dict[str, Any] = runs[0]
        """The run's metadata: run_id, episodes, scene_ids and what the writer was given."""
        try:
            entries = [EpisodeEntry(**values) for name, values in records if name == channels.EPISODE_RECORD]
        except TypeError as exc:
            raise EpisodeLogError(f"{self.path}: malformed episode record: {exc}") from None
        self.episodes: tuple[EpisodeEntry, ...] = tuple(sorted(entries, key=lambda e: e.start_ns))
        """Every episode of the file, in the order they were written."""

    def _check_ends(self) -> None:
        try:
            with open(self.path, "rb") as handle:
                head = handle.read(len(MCAP0_MAGIC))
                handle.seek(0, 2)
                size = handle.tell()
                handle.seek(max(size - len(MCAP0_MAGIC), 0))
                tail = handle.read()
        except FileNotFoundError:
            raise EpisodeLogError(f"{self.path}: no such file") from None
        except OSError as exc:
            raise EpisodeLogError(f"{self.path}: cannot read it: {exc.strerror or exc}") from None
        if head != MCAP0_MAGIC:
            raise EpisodeLogError(f"{self.path}: not an MCAP file")
        if size < 2 * len(MCAP0_MAGIC) or tail != MCAP0_MAGIC:
            raise EpisodeLogError(
                f"{self.path}: truncated (the MCAP file does not end; was its writer stopped?)"
            )

    @contextmanager
    def _reading(self, what: str) -> Iterator[Any]:
        """An mcap reader over the file; any decoding failure inside becomes an EpisodeLogError."""
        with open(self.path, "rb") as handle:
            try:
                yield make_reader(handle, validate_crcs=True)
            except EpisodeLogError:
                raise  # already says what is wrong (it is a ValueError too)
            except _DAMAGE as exc:
                raise EpisodeLogError(f"{self.path}: corrupt{what}: {type(exc).__name__}: {exc}") from None

    def entry(self, episode_index: int) -> EpisodeEntry:
        """The episode with this index; EpisodeLogError names the ones the file holds otherwise."""
        for entry in self.episodes:
            if entry.episode_index == episode_index:
                return entry
        held = ", ".join(str(e.episode_index) for e in self.episodes) or "none"
        raise EpisodeLogError(f"{self.path} holds no episode {episode_index} (episodes: {held})")

    def read(self, episode_index: int, images: bool = True) -> RecordedEpisode:
        """The episode's steps, scores and (with `images`) its observation and target frames."""
        entry = self.entry(episode_index)
        topics = [channels.ACTION.topic, channels.LABEL.topic, channels.STEP.topic, channels.SCORES.topic]
        if images:
            topics += [channels.OBSERVATION.topic, channels.TARGET.topic]
        found: dict[str, list[dict[str, Any]]] = {topic: [] for topic in topics}
        with self._reading(f" (episode {episode_index})") as reader:
            for _, channel, message in reader.iter_messages(
                topics=topics, starting_at=entry.start_ns, ending_before=entry.end_ns
            ):
                found[channel.topic].append(json.loads(message.data))
            expected = {
                channels.ACTION.topic: entry.steps,
                channels.LABEL.topic: entry.steps,
                channels.STEP.topic: entry.steps,
            }
            expected[channels.SCORES.topic] = 1
            if images:
                expected[channels.OBSERVATION.topic] = expected[channels.TARGET.topic] = entry.frames
            for topic, count in expected.items():
                if len(found[topic]) != count:
                    raise EpisodeLogError(
                        f"{self.path}: episode {episode_index} has {len(found[topic])} {topic} "
                        f"messages, its record says {count}"
                    )
            steps = tuple(
                RecordedStep(
                    index=action["step"],
                    action=decode_action(action["action"]),
                    name=action["name"],
                    label=_label(label.get("label")),
                    result=result,
                )
                for action, label, result in zip(
                    found[channels.ACTION.topic],
                    found[channels.LABEL.topic],
                    found[channels.STEP.topic],
                    strict=True,
                )
            )
            if [s.index for s in steps] != list(range(entry.steps)):
                raise EpisodeLogError(f"{self.path}: episode {episode_index}'s steps are out of order")
            observations = tuple(decode_image(m) for m in found.get(channels.OBSERVATION.topic, []))
            targets = tuple(decode_image(m) for m in found.get(channels.TARGET.topic, []))
        return RecordedEpisode(entry, steps, observations, targets, found[channels.SCORES.topic][0])


def _label(label: dict[str, Any] | None) -> dict[str, Any] | None:
    return None if label is None else {**label, "action": decode_action(label["action"])}
