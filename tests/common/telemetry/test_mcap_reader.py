"""EpisodeLogReader: episodes read back exactly as run, and clear errors for files that are not good logs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from cli import main
from common.env.break_and_make import BreakAndMakeEnv
from common.errors import EpisodeLogError, InstructioNetError
from common.rollout.episode import EpisodeRun
from common.rollout.policy import Mixture, RandomPolicy
from common.telemetry import channels, mcap_crc
from common.telemetry.mcap_reader import EpisodeLogReader
from common.telemetry.mcap_writer import EpisodeLogWriter, log_episodes
from common.telemetry.replay import replay_episodes
from tests.fakes import FakeRenderer


def test_actions_labels_images_and_scores_read_back_exactly(tmp_path: Path) -> None:
    env = BreakAndMakeEnv(renderer=FakeRenderer(), dataset="rc-2", split="test")
    policy = Mixture(0.5, RandomPolicy(env.action_space))
    run = EpisodeRun(env, seed=11, index=1)
    steps, frames = [], [run.observation]
    while not run.ended:
        (action,) = policy.act([run.input()], run.rng)
        steps.append(run.advance(action, policy.version))
        frames.append(run.observation)
    path = tmp_path / "run.mcap"
    with EpisodeLogWriter(path, {"run_id": "r"}) as writer:
        writer.write_episode(
            steps, episode_index=7, seed=11, scene_index=1, dataset="rc-2", final_observation=run.observation
        )
    log = EpisodeLogReader(path)
    (entry,) = log.episodes
    assert (entry.episode_index, entry.seed, entry.scene_index, entry.steps) == (7, 11, 1, len(steps))
    episode = log.read(7)
    assert episode.scores == {**steps[-1].info["scores"], "episode": 7, "steps": len(steps),
                              "terminated": entry.terminated, "truncated": entry.truncated,
                              "gave_up": entry.gave_up}  # fmt: skip
    for recorded, step in zip(episode.steps, steps, strict=True):
        assert recorded.action.keys() == step.action.keys()
        for key, value in step.action.items():
            got = recorded.action[key]
            if isinstance(value, np.ndarray):  # pixels come back as int64 (row, col) arrays
                assert (
                    isinstance(got, np.ndarray) and got.dtype == np.int64 and got.tolist() == value.tolist()
                )
            else:
                assert type(got) is int and got == value
        assert step.expert is not None and recorded.label is not None
        assert recorded.label["kind"] == step.expert.kind
        assert recorded.label["action"]["mode"] == step.expert.action["mode"]
        assert recorded.result["code"] == step.info["code"] and recorded.result["reward"] == step.reward
    assert len(episode.observations) == len(frames) == entry.frames
    for got, want in zip(episode.observations, frames, strict=True):
        np.testing.assert_array_equal(got, want["image"])
    for got, want in zip(episode.targets, frames, strict=True):
        np.testing.assert_array_equal(got, want["target_image"])


def test_an_unlabelled_evaluation_reads_back_without_labels_and_replays(tmp_path: Path) -> None:
    space = BreakAndMakeEnv(renderer=FakeRenderer(), dataset="rc-2").action_space
    path = log_episodes(
        tmp_path / "eval.mcap",
        RandomPolicy(space),
        dataset="rc-2",
        episodes=2,
        env_options={"max_steps": 5},
        renderer=FakeRenderer(),
        label=False,
        stop_on_give_up=False,
    )
    log = EpisodeLogReader(path)
    episodes = [log.read(e.episode_index, images=False) for e in log.episodes]
    assert all(1 <= len(e.steps) <= 5 and e.entry.ending != "gave up" for e in episodes)  # no expert ran
    assert {s.label is None for e in episodes for s in e.steps} == {True}
    assert episodes[0].observations == () and episodes[0].entry.env["max_steps"] == 5
    assert all(r.reproduced for r in replay_episodes(episodes, renderer=FakeRenderer()))


def test_listing_reads_the_metadata(mixed_log: Path) -> None:
    log = EpisodeLogReader(mixed_log)
    assert [e.episode_index for e in log.episodes] == list(range(6))
    assert [e.seed for e in log.episodes] == list(range(10, 16))
    assert log.run["run_id"] == "test-run" and log.run["scene_ids"] == list(range(6))
    assert {e.ending for e in log.episodes} >= {"terminated", "gave up"}
    with pytest.raises(EpisodeLogError, match=r"holds no episode 6 \(episodes: 0, 1, 2, 3, 4, 5\)"):
        log.entry(6)


def _damaged(tmp_path: Path, data: bytes, name: str) -> Path:
    path = tmp_path / name
    path.write_bytes(data)
    return path


def test_bad_files_are_clear_errors(tmp_path: Path, expert_log: Path) -> None:
    good = expert_log.read_bytes()
    with open(expert_log, "rb") as handle:
        summary = make_reader(handle).get_summary()
    assert summary is not None
    chunk = summary.chunk_indexes[0]
    middle = chunk.chunk_start_offset + chunk.chunk_length // 2  # inside the messages' compressed data
    flipped = bytearray(good)
    flipped[middle : middle + 64] = bytes(b ^ 0xFF for b in flipped[middle : middle + 64])
    cases = {
        "no such file": tmp_path / "missing.mcap",
        "not an MCAP file": _damaged(tmp_path, b"episode 0: seed 0\n" * 10, "notes.mcap"),
        "truncated": _damaged(tmp_path, good[: len(good) // 2], "cut.mcap"),
        "corrupt": _damaged(tmp_path, bytes(flipped), "flipped.mcap"),
        "cannot read it": tmp_path,
    }
    for expected, path in cases.items():
        with pytest.raises(EpisodeLogError, match=expected) as caught:
            log = EpisodeLogReader(path)
            for entry in log.episodes:  # damage in a chunk shows when its messages are read
                log.read(entry.episode_index)
        assert isinstance(caught.value, InstructioNetError) and str(path) in str(caught.value)


def test_an_mcap_file_of_someone_else_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "other.mcap"
    with open(path, "wb") as handle:
        writer = Writer(handle)
        writer.start()
        writer.add_metadata("robot", {"name": "r2"})
        writer.finish()
    with pytest.raises(EpisodeLogError, match="not an InstructioNet episode log"):
        EpisodeLogReader(path)


def test_another_format_version_is_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "future.mcap"
    monkeypatch.setattr(channels, "FORMAT_VERSION", 2)
    EpisodeLogWriter(path).close()
    monkeypatch.undo()
    with pytest.raises(EpisodeLogError, match="format version 2; this reader reads version 1"):
        EpisodeLogReader(path)


def _flip(data: bytes, offset: int) -> bytes:
    flipped = bytearray(data)
    flipped[offset] ^= 0x01
    return bytes(flipped)


def test_a_flipped_byte_in_the_header_or_the_summary_is_corrupt(tmp_path: Path, expert_log: Path) -> None:
    good = expert_log.read_bytes()
    mcap_crc.verify(expert_log)  # the writer sealed the data section's CRC
    summary_start = int.from_bytes(good[-8 - 29 + 9 : -8 - 29 + 17], "little")
    places = {
        "header": 8 + 9 + 4 + 2,  # inside the Header record's profile string, outside any chunk
        "summary": summary_start + 30,
        "data end": summary_start - 2,
    }
    for name, offset in places.items():
        path = _damaged(tmp_path, _flip(good, offset), f"{name.replace(' ', '-')}.mcap")
        with pytest.raises(EpisodeLogError, match="corrupt"):
            EpisodeLogReader(path)
        assert main(["episode", "replay", str(path)]) == 2, name
        assert main(["episode", "show", str(path), "--episode", "0", "--out", str(tmp_path / "s.png")]) == 2
