"""Dataset shards: reproducibility, random access vs streaming, round trips and every error path."""

from __future__ import annotations

import hashlib
import json
import tarfile
from pathlib import Path

import pytest

from common.data.layout import FORMAT_VERSION, member_name
from common.data.reader import Dataset
from common.data.registry import DATASETS, generate_scene, generator_for, scene_rng
from common.data.writer import write_dataset
from common.errors import DatasetError
from common.scene.ldraw import scene_to_text

SPLITS = {"train": 12, "test": 5}


def _make(out: Path, **kwargs: object) -> Path:
    args: dict = {"splits": SPLITS, "seed": 3, "shard_size": 5, "progress": False} | kwargs
    return write_dataset("rc-4", out, **args)


@pytest.fixture(scope="module")
def made(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _make(tmp_path_factory.mktemp("ds"))


def _shard_hashes(json_path: Path) -> list[str]:
    doc = json.loads(json_path.read_text())
    return [s["sha256"] for split in doc["splits"].values() for s in split["shards"]]


def test_layout_and_json(made: Path) -> None:
    doc = json.loads(made.read_text())
    assert made.name == "rc-4.json"
    assert doc["name"] == "rc-4" and doc["format_version"] == FORMAT_VERSION and doc["seed"] == 3
    assert doc["generator"]["type"] == "RCConfig" and doc["generator"]["bricks"] == 4
    train = doc["splits"]["train"]
    assert train["count"] == 12
    assert [s["path"] for s in train["shards"]] == [f"rc-4/train-{i:06d}.tar" for i in range(3)]
    assert [s["count"] for s in train["shards"]] == [5, 5, 2]
    for shard in train["shards"]:
        data = (made.parent / shard["path"]).read_bytes()
        assert hashlib.sha256(data).hexdigest() == shard["sha256"]
    assert doc["max_instances"] == 4
    assert doc["class_labels"]["wing_3x6_right"] == 22 and len(doc["class_labels"]) == 6
    assert doc["colors"] == [1, 4, 7, 14, 22, 25]
    assert not list(made.parent.rglob("*.tmp"))


def test_members_are_plain_reproducible_mpd(made: Path) -> None:
    with tarfile.open(made.parent / "rc-4" / "test-000000.tar") as tar:
        members = tar.getmembers()
        assert [m.name for m in members] == [member_name("rc-4", "test", i) for i in range(5)]
        assert all(m.mtime == 0 and m.uid == 0 and m.gid == 0 and m.isfile() for m in members)
        f = tar.extractfile(members[2])
        assert f is not None
        text = f.read().decode()
    assert text.startswith("0 FILE rc-4_test_00000002.mpd\n0 Main\n")
    expected = generate_scene(generator_for("rc-4"), 3, "test", 2)
    assert text == scene_to_text(expected, name="rc-4_test_00000002", kind="mpd")


def test_max_edges_is_max_over_scenes(made: Path) -> None:
    ds = Dataset.open(made)
    edges = [len(s.edges()) for split in ds.splits for s in ds.iter_scenes(split)]
    assert ds.max_edges == max(edges)
    assert ds.max_instances == max(len(s) for s in ds.iter_scenes("train"))


def test_same_seed_same_bytes(made: Path, tmp_path: Path) -> None:
    again = _make(tmp_path / "again")
    assert again.read_bytes() == made.read_bytes()
    assert _shard_hashes(again) == _shard_hashes(made)
    other = _make(tmp_path / "other", seed=4)
    assert _shard_hashes(other) != _shard_hashes(made)


def test_workers_do_not_change_output(made: Path, tmp_path: Path) -> None:
    parallel = _make(tmp_path / "par", workers=2)
    assert parallel.read_bytes() == made.read_bytes()


def test_shard_size_does_not_change_scenes(made: Path, tmp_path: Path) -> None:
    one = Dataset.open(_make(tmp_path / "one", shard_size=100))
    ds = Dataset.open(made)
    assert len(one.shards("train")) == 1
    for split in SPLITS:
        assert list(one.iter_texts(split)) == list(ds.iter_texts(split))


def test_splits_have_independent_streams(tmp_path: Path) -> None:
    # Adding a val split or changing the train count must not change the test scenes.
    a = Dataset.open(write_dataset("rc-4", tmp_path / "a", {"train": 2, "test": 3}, progress=False))
    b = Dataset.open(write_dataset("rc-4", tmp_path / "b", {"test": 3, "val": 1}, progress=False))
    assert list(a.iter_texts("test")) == list(b.iter_texts("test"))
    assert a.scene_text("train", 0) != a.scene_text("test", 0).replace("_test_", "_train_")
    assert scene_rng(0, "val", 5).integers(1 << 30) == scene_rng(0, "val", 5).integers(1 << 30)


def test_random_access_equals_streaming(made: Path) -> None:
    ds = Dataset.open(made)
    for split in SPLITS:
        streamed = list(ds.iter_texts(split))
        assert len(streamed) == ds.count(split) == SPLITS[split]
        for index in [*range(ds.count(split) - 1, -1, -1)]:  # backwards: seeks across shards
            assert ds.scene_text(split, index) == streamed[index]


def test_round_trip_equals_generated_assembly(made: Path) -> None:
    ds = Dataset.open(made)
    gen = generator_for("rc-4")
    for split in SPLITS:
        for index, scene in enumerate(ds.iter_scenes(split)):
            generated = generate_scene(gen, 3, split, index).assembly()
            assert scene.assembly().equals(generated)
            assert ds.scene(split, index).assembly().equals(generated)


def test_open_variants(made: Path, tmp_path: Path) -> None:
    assert Dataset.open(made).name == "rc-4"
    assert Dataset.open(made.parent).path == made
    assert Dataset.open(str(made.parent), name="rc-4").path == made
    ds = Dataset.open(made)
    assert ds.splits == ("train", "test") and ds.count("test") == 5
    assert ds.summary()["splits"] == {"train": {"count": 12, "shards": 3}, "test": {"count": 5, "shards": 1}}
    ds.verify()


def test_open_directory_errors(made: Path, tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="no dataset JSON"):
        Dataset.open(tmp_path)
    write_dataset("rc-2", made.parent, {"test": 1}, progress=False)
    try:
        with pytest.raises(DatasetError, match="2 dataset JSONs"):
            Dataset.open(made.parent)
        assert Dataset.open(made.parent, name="rc-2").count("test") == 1
    finally:
        (made.parent / "rc-2.json").unlink()
    with pytest.raises(DatasetError, match="not found"):
        Dataset.open(tmp_path / "missing.json")
    with pytest.raises(DatasetError, match="not found"):
        Dataset.open(made.parent, name="rc-8")


def _copy(made: Path, dest: Path) -> Path:
    import shutil

    shutil.copytree(made.parent, dest)
    return dest / made.name


def test_bad_json(tmp_path: Path, made: Path) -> None:
    path = _copy(made, tmp_path / "c")
    path.write_text("{not json")
    with pytest.raises(DatasetError, match="cannot read dataset JSON"):
        Dataset.open(path)
    doc = json.loads(made.read_text())
    path.write_text(json.dumps(doc | {"format_version": 99}))
    with pytest.raises(DatasetError, match="unsupported format_version 99"):
        Dataset.open(path)
    path.write_text(json.dumps({k: v for k, v in doc.items() if k != "max_edges"}))
    with pytest.raises(DatasetError, match="malformed"):
        Dataset.open(path)
    doc["splits"]["test"]["count"] = 6
    path.write_text(json.dumps(doc))
    with pytest.raises(DatasetError, match="count 6"):
        Dataset.open(path)


def test_unknown_name_and_split(tmp_path: Path, made: Path) -> None:
    with pytest.raises(DatasetError, match=r"unknown dataset 'rc-9'.*rc-2, rc-4, rc-8"):
        write_dataset("rc-9", tmp_path, {"train": 1}, progress=False)
    assert not (tmp_path / "rc-9").exists()
    with pytest.raises(DatasetError, match="unknown split 'dev'"):
        write_dataset("rc-2", tmp_path, {"dev": 1}, progress=False)
    ds = Dataset.open(made)
    with pytest.raises(DatasetError, match="no split 'val'"):
        ds.scene("val", 0)
    with pytest.raises(DatasetError, match="no split"):
        list(ds.iter_scenes("dev"))
    assert set(DATASETS) >= {"rc-2", "rc-4", "rc-8"}


@pytest.mark.parametrize(
    "kwargs",
    [
        {"splits": {"train": -1}},
        {"splits": {"train": 0}},
        {"shard_size": 0},
        {"workers": 0},
        {"seed": -1},
        {"splits": {"dev": 1}},
    ],
)
def test_bad_write_arguments_create_nothing(tmp_path: Path, kwargs: dict) -> None:
    args: dict = {"splits": {"train": 1}, "progress": False} | kwargs
    with pytest.raises(DatasetError):
        write_dataset("rc-2", tmp_path / "out", **args)
    assert not (tmp_path / "out").exists()


def test_output_that_is_a_file(tmp_path: Path) -> None:
    (tmp_path / "file").write_text("x")
    with pytest.raises(DatasetError, match=r"file: exists and is not a directory"):
        write_dataset("rc-2", tmp_path / "file" / "below", {"train": 1}, progress=False)
    (tmp_path / "rc-2").write_text("x")
    with pytest.raises(DatasetError, match=r"rc-2: exists and is not a directory"):
        write_dataset("rc-2", tmp_path, {"train": 1}, progress=False)


@pytest.mark.parametrize("index", [-1, 5, 10**9])
def test_bad_index(made: Path, index: int) -> None:
    with pytest.raises(DatasetError, match=f"index {index} out of range"):
        Dataset.open(made).scene_text("test", index)


def test_missing_shard_fails_at_open(tmp_path: Path, made: Path) -> None:
    path = _copy(made, tmp_path / "c")
    shard = path.parent / "rc-4" / "train-000001.tar"
    shard.unlink()
    with pytest.raises(DatasetError, match=rf"{shard}: shard missing"):
        Dataset.open(path)
    shard.mkdir()
    with pytest.raises(DatasetError, match=rf"{shard}: shard is not a file"):
        Dataset.open(path)


def test_truncated_shard_fails_at_open(tmp_path: Path, made: Path) -> None:
    path = _copy(made, tmp_path / "c")
    shard = path.parent / "rc-4" / "test-000000.tar"
    size = shard.stat().st_size
    shard.write_bytes(shard.read_bytes()[:1536])  # the first member and a half
    with pytest.raises(DatasetError, match=rf"{shard}: shard is 1536 bytes, the dataset JSON says {size} "):
        Dataset.open(path)


def test_shard_of_the_wrong_size_fails_at_open(tmp_path: Path, made: Path) -> None:
    path = _copy(made, tmp_path / "c")
    shard = path.parent / "rc-4" / "train-000002.tar"
    shard.write_bytes(shard.read_bytes() + bytes(tarfile.RECORDSIZE))  # whole records, still a tar
    with pytest.raises(
        DatasetError, match=r"train-000002\.tar: shard is 20480 bytes, .*\(not the shard that was written\)"
    ):
        Dataset.open(path)


def test_json_without_sizes_gets_the_structural_check(tmp_path: Path, made: Path) -> None:
    path = _copy(made, tmp_path / "c")
    doc = json.loads(path.read_text())
    for split in doc["splits"].values():
        for entry in split["shards"]:
            del entry["bytes"]
    path.write_text(json.dumps(doc))
    assert Dataset.open(path).scene_text("test", 4)
    shard = path.parent / "rc-4" / "test-000000.tar"
    shard.write_bytes(shard.read_bytes()[:-100])
    with pytest.raises(DatasetError, match=rf"{shard}: .* not a whole tar file .*: truncated"):
        Dataset.open(path)


def test_corrupt_tar_of_the_right_size(tmp_path: Path, made: Path) -> None:
    path = _copy(made, tmp_path / "c")
    shard = path.parent / "rc-4" / "test-000000.tar"
    shard.write_bytes(b"x" * shard.stat().st_size)
    ds = Dataset.open(path)  # sizes match: only reading finds the damage
    with pytest.raises(DatasetError, match=r"test-000000\.tar: corrupt shard"):
        ds.scene_text("test", 0)
    with pytest.raises(DatasetError, match="corrupt shard"):
        list(ds.iter_texts("test"))
    with pytest.raises(DatasetError, match="sha256 mismatch"):
        ds.verify()


def test_wrong_members(tmp_path: Path, made: Path) -> None:
    path = _copy(made, tmp_path / "c")
    shard = path.parent / "rc-4" / "test-000000.tar"
    size = shard.stat().st_size
    # A valid tar (of the same size: tar files are whole 10 KiB records) whose members are not scenes.
    with tarfile.open(shard, "w") as tar:
        tar.add(path, arcname="other.json")
    assert shard.stat().st_size == size
    with pytest.raises(DatasetError, match="expected the file 'rc-4_test_00000000.mpd'"):
        Dataset.open(path).scene("test", 0)


def test_sha_mismatch(tmp_path: Path, made: Path) -> None:
    path = _copy(made, tmp_path / "c")
    shard = path.parent / "rc-4" / "train-000002.tar"
    data = bytearray(shard.read_bytes())
    data[600] ^= 0x01  # one bit inside the first member's text
    shard.write_bytes(bytes(data))
    ds = Dataset.open(path)
    with pytest.raises(DatasetError, match=r"train-000002\.tar: sha256 mismatch"):
        ds.verify()


def test_corrupt_member_text(tmp_path: Path, made: Path) -> None:
    path = _copy(made, tmp_path / "c")
    shard = path.parent / "rc-4" / "test-000000.tar"
    data = bytearray(shard.read_bytes())
    start = data.index(b"1 ", 512 + 60)  # the first part line of member 0
    data[start : start + 2] = b"7 "  # an unknown LDraw line type
    shard.write_bytes(bytes(data))
    with pytest.raises(DatasetError, match="corrupt scene.*rc-4_test_00000000.mpd"):
        Dataset.open(path).scene("test", 0)
