"""EpisodeLogWriter: the channels, schemas, messages and metadata that Foxglove reads; atomic files."""

from __future__ import annotations

import base64
import dataclasses
import io
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from PIL import Image

from common.env.break_and_make import BreakAndMakeEnv
from common.rollout.episode import run_episode
from common.rollout.policy import ExpertPolicy
from common.telemetry import channels
from common.telemetry.mcap_reader import EpisodeLogReader
from common.telemetry.mcap_writer import EpisodeLogWriter, remove_abandoned
from tests.fakes import FakeRenderer

TOPICS = {"/observation", "/target", "/action", "/expert", "/step", "/scores"}


def _messages(path: Path) -> list[tuple[str, int, dict]]:
    with open(path, "rb") as handle:
        return [
            (channel.topic, message.log_time, json.loads(message.data))
            for _, channel, message in make_reader(handle).iter_messages()
        ]


def test_channels_are_json_with_json_schemas_and_images_are_foxglove_compressed_images(
    expert_log: Path,
) -> None:
    with open(expert_log, "rb") as handle:
        summary = make_reader(handle).get_summary()
    assert summary is not None
    channels = {c.topic: c for c in summary.channels.values()}
    assert set(channels) == TOPICS
    for channel in channels.values():
        schema = summary.schemas[channel.schema_id]
        assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
        assert json.loads(schema.data)["type"] == "object"
    for topic in ("/observation", "/target"):
        schema = summary.schemas[channels[topic].schema_id]
        assert schema.name == "foxglove.CompressedImage"
        properties = json.loads(schema.data)["properties"]
        assert properties["data"] == {"type": "string", "contentEncoding": "base64"}
        assert set(properties) == {"timestamp", "frame_id", "data", "format"}
    names = {
        summary.schemas[c.schema_id].name for t, c in channels.items() if t not in ("/observation", "/target")
    }
    assert names == {"instructionet.ActionTaken", "instructionet.ExpertLabel", "instructionet.StepResult",
                     "instructionet.EpisodeScores"}  # fmt: skip


_FOXGLOVE_TYPES = {"boolean", "string", "number", "integer", "object", "array"}


def _foxglove_can_parse(schema: dict, where: str) -> None:
    """What Foxglove's JSON schema reader takes (its parseJsonSchema, mcap-support).

    One plain type per field, objects with properties, arrays of typed items, strings plain or base64.
    """
    assert schema.get("type") == "object" and isinstance(schema.get("properties"), dict), where
    for name, field in schema["properties"].items():
        kind = field.get("type")
        assert kind in _FOXGLOVE_TYPES, f"{where}.{name}: type {kind!r}"
        if kind == "object":
            _foxglove_can_parse(field, f"{where}.{name}")
        elif kind == "array":
            assert field["items"]["type"] in _FOXGLOVE_TYPES - {"array"}, f"{where}.{name}"
        elif kind == "string":
            assert field.get("contentEncoding") in (None, "base64"), f"{where}.{name}"


_PYTHON_TYPES = {
    "boolean": bool,
    "string": str,
    "number": (int, float),
    "integer": int,
    "object": dict,
    "array": list,
}


def _conforms(value: object, schema: dict, where: str) -> None:
    """The message has the schema's types and required fields (bool is not an integer here)."""
    kind = schema["type"]
    assert isinstance(value, _PYTHON_TYPES[kind]), f"{where}: {value!r} is not {kind}"
    assert not (isinstance(value, bool) and kind in ("integer", "number")), where
    if kind == "object":
        assert isinstance(value, dict)
        assert set(schema.get("required", ())) <= set(value), f"{where}: missing {schema.get('required')}"
        for name, field in schema.get("properties", {}).items():
            if name in value:
                _conforms(value[name], field, f"{where}.{name}")
    elif kind == "array":
        assert isinstance(value, list)
        for i, item in enumerate(value):
            _conforms(item, schema["items"], f"{where}[{i}]")


@pytest.mark.parametrize("spec", channels.CHANNELS, ids=lambda spec: spec.topic)
def test_every_schema_is_one_foxglove_reads(spec: channels.ChannelSpec) -> None:
    _foxglove_can_parse(spec.schema, spec.topic)


@pytest.mark.parametrize("log", ["expert_log", "mixed_log"])
def test_every_message_conforms_to_its_schema(log: str, request: pytest.FixtureRequest) -> None:
    schemas = {spec.topic: spec.schema for spec in channels.CHANNELS}
    for topic, _, message in _messages(request.getfixturevalue(log)):
        _conforms(message, schemas[topic], topic)


def test_images_are_png_in_base64_stamped_with_the_synthetic_clock(expert_log: Path) -> None:
    images = [(t, m) for topic, t, m in _messages(expert_log) if topic == "/observation"]
    first_episode = [(t, m) for t, m in images if t < channels.EPISODE_GAP_NS]
    assert [t for t, _ in first_episode] == [i * channels.STEP_NS for i in range(len(first_episode))]
    for time_ns, message in first_episode:
        assert message["format"] == "png" and message["frame_id"] == "observation"
        assert message["timestamp"] == {"sec": time_ns // 10**9, "nsec": time_ns % 10**9}
        image = np.asarray(Image.open(io.BytesIO(base64.b64decode(message["data"]))))
        assert image.shape == (128, 128, 3) and image.dtype == np.uint8


def test_every_step_has_its_action_label_and_result_and_every_episode_its_scores(expert_log: Path) -> None:
    messages = _messages(expert_log)
    by_topic = {topic: [m for t, _, m in messages if t == topic] for topic in TOPICS}
    steps = len(by_topic["/action"])
    assert len(by_topic["/expert"]) == len(by_topic["/step"]) == steps > 0
    assert len(by_topic["/observation"]) == len(by_topic["/target"]) == steps + 3  # + each final frame
    assert [m["episode"] for m in by_topic["/scores"]] == [0, 1, 2]
    for scores in by_topic["/scores"]:
        assert scores["terminated"] and scores["f1a"] == 1.0 and scores["aed"] == 0.0
    action = by_topic["/action"][0]
    assert action["name"] == "disassemble" and len(action["action"]["click"]) == 2
    assert by_topic["/expert"][0]["labelled"]
    label = by_topic["/expert"][0]["label"]
    assert label["valid"] and label["kind"] == "disassemble" and label["action"] == action["action"]
    assert by_topic["/step"][0]["code"] == "ok" and by_topic["/step"][-1]["terminated"]


def test_metadata_holds_the_run_and_each_episode(expert_log: Path) -> None:
    with open(expert_log, "rb") as handle:
        records = [
            (m.name, {k: json.loads(v) for k, v in m.metadata.items()})
            for m in make_reader(handle).iter_metadata()
        ]
    names = [name for name, _ in records]
    assert names.count(channels.FORMAT_RECORD) == names.count(channels.RUN_RECORD) == 1
    assert names.count(channels.EPISODE_RECORD) == 3
    run = dict(records)[channels.RUN_RECORD]
    assert run["run_id"] == "test-run" and run["config"] == {"preset": "rc2-cpu", "alpha": 0.5}
    assert run["dataset"] == "rc-2" and run["seed"] == 0 and run["policy_version"] == 0
    assert run["scene_ids"] == [0, 1, 2] and run["episodes"] == 3
    episodes = [values for name, values in records if name == channels.EPISODE_RECORD]
    assert [(e["episode_index"], e["seed"], e["scene_index"]) for e in episodes] == [
        (0, 0, 0),
        (1, 1, 1),
        (2, 2, 2),
    ]
    assert episodes[0]["env"]["dataset"] == "rc-2" and episodes[0]["env"]["split"] == "test"
    assert episodes[0]["env"]["max_steps"] == 512  # the full env config, not only what was given


def _expert_steps() -> list:
    env = BreakAndMakeEnv(renderer=FakeRenderer(), dataset="rc-2", split="test")
    return list(run_episode(env, ExpertPolicy(), seed=0, index=0))


def test_the_file_appears_only_when_closed_and_a_failed_block_leaves_nothing(tmp_path: Path) -> None:
    steps = _expert_steps()
    path = tmp_path / "run.mcap"
    writer = EpisodeLogWriter(path, {"run_id": "r"})
    writer.write_episode(steps, episode_index=0, seed=0, scene_index=0, dataset="rc-2")
    assert not path.exists()  # only the temporary file, under another name
    writer.close()
    assert path.is_file() and [p.name for p in tmp_path.iterdir()] == ["run.mcap"]
    before = path.read_bytes()
    with pytest.raises(RuntimeError, match="crash"), EpisodeLogWriter(path) as failing:
        failing.write_episode(steps, episode_index=0, seed=0, scene_index=0, dataset="rc-2")
        raise RuntimeError("crash")
    assert path.read_bytes() == before and [p.name for p in tmp_path.iterdir()] == ["run.mcap"]


def test_what_a_killed_writer_left_is_removed_and_a_live_writers_file_stays(tmp_path: Path) -> None:
    killed = (
        "import os, sys; from common.telemetry.mcap_writer import EpisodeLogWriter; "
        "EpisodeLogWriter(sys.argv[1]); os._exit(9)"  # dies before close(), like a kill -9
    )
    subprocess.run([sys.executable, "-c", killed, str(tmp_path / "a.mcap")], check=False, timeout=60)
    (abandoned,) = tmp_path.glob(".a.mcap.*.tmp")
    with EpisodeLogWriter(tmp_path / "b.mcap") as live:
        assert remove_abandoned(tmp_path) == [abandoned]
        assert [p.name for p in tmp_path.iterdir()] == [live._tmp.name]
    assert remove_abandoned(tmp_path) == [] and [p.name for p in tmp_path.iterdir()] == ["b.mcap"]


def test_a_run_id_is_generated_when_missing(tmp_path: Path) -> None:
    with EpisodeLogWriter(tmp_path / "a.mcap") as a, EpisodeLogWriter(tmp_path / "b.mcap") as b:
        assert a.run["run_id"] != b.run["run_id"] and len(a.run["run_id"]) == 12


@pytest.mark.parametrize(
    ("metadata", "error", "match"),
    [
        ({"scene_ids": [1]}, ValueError, "filled in by the writer"),
        ({"config": object()}, TypeError, "not JSON serializable"),
    ],
)
def test_bad_run_metadata_is_refused(tmp_path: Path, metadata: dict, error: type, match: str) -> None:
    with pytest.raises(error, match=match):
        EpisodeLogWriter(tmp_path / "run.mcap", metadata)


def test_bad_episodes_are_refused(tmp_path: Path) -> None:
    steps = _expert_steps()
    with EpisodeLogWriter(tmp_path / "run.mcap") as writer:
        writer.write_episode(steps, episode_index=0, seed=0, scene_index=0, dataset="rc-2")
        with pytest.raises(ValueError, match="episode 0 is already in"):
            writer.write_episode(steps, episode_index=0, seed=0, scene_index=0, dataset="rc-2")
        with pytest.raises(ValueError, match="in order from index 0"):
            writer.write_episode(steps[1:], episode_index=1, seed=0, scene_index=0, dataset="rc-2")
        with pytest.raises(ValueError, match="no scores"):
            writer.write_episode(steps[:-1], episode_index=1, seed=0, scene_index=0, dataset="rc-2")
        with pytest.raises(TypeError, match="unexpected keyword argument 'colour'"):
            writer.write_episode(
                steps, episode_index=1, seed=0, scene_index=0, dataset="rc-2", env_options={"colour": 1}
            )


def test_an_unlabelled_step_has_no_label_field(tmp_path: Path) -> None:
    steps = _expert_steps()
    path = tmp_path / "run.mcap"
    with EpisodeLogWriter(path) as writer:
        unlabelled = [dataclasses.replace(step, expert=None) for step in steps]
        writer.write_episode(unlabelled, episode_index=0, seed=0, scene_index=0, dataset="rc-2")
    labels = [m for topic, _, m in _messages(path) if topic == "/expert"]
    assert labels == [{"episode": 0, "step": i, "labelled": False} for i in range(len(steps))]


def test_an_episode_that_cannot_be_encoded_writes_nothing(tmp_path: Path) -> None:
    steps = _expert_steps()
    path = tmp_path / "run.mcap"
    with EpisodeLogWriter(path) as writer:
        broken = [*steps[:-1], dataclasses.replace(steps[-1], action={"mode": object()})]
        with pytest.raises(ValueError, match="cannot record action field 'mode'"):
            writer.write_episode(broken, episode_index=0, seed=0, scene_index=0, dataset="rc-2")
        writer.write_episode(steps, episode_index=1, seed=0, scene_index=0, dataset="rc-2")
    log = EpisodeLogReader(path)
    assert [e.episode_index for e in log.episodes] == [1]
    assert len(log.read(1).steps) == len(steps)
