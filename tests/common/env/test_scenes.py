"""Scene sources for the env: names and paths as distinct options, and index errors naming the range."""

from __future__ import annotations

from pathlib import Path

import pytest

from common.data.writer import write_dataset
from common.env.scenes import GeneratedScenes, StoredScenes, open_scenes
from common.errors import DatasetError


@pytest.fixture(scope="module")
def stored(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_dataset("rc-2", tmp_path_factory.mktemp("ds"), {"test": 3}, seed=1, progress=False)


def test_out_of_range_index_names_the_valid_range(stored: Path) -> None:
    generated = open_scenes("rc-4")
    with pytest.raises(
        DatasetError, match=r"^index 5000 out of range: split 'test' of rc-4 has 1000 scenes \(0\.\.999\)$"
    ):
        generated.scene("test", 5000)
    with pytest.raises(
        DatasetError, match=r"index -1 out of range: split 'train' of rc-4 has 50000 scenes \(0\.\.49999\)"
    ):
        generated.scene("train", -1)
    with pytest.raises(
        DatasetError, match=r"rc-2\.json: index 3 out of range: split 'test' of rc-2 has 3 scenes \(0\.\.2\)$"
    ):
        open_scenes(path=stored).scene("test", 3)


def test_names_and_paths_are_distinct_options(
    stored: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    assert isinstance(open_scenes("rc-4", seed=2), GeneratedScenes)
    assert isinstance(open_scenes(path=stored), StoredScenes)
    assert isinstance(open_scenes(path=str(stored.parent)), StoredScenes)
    assert isinstance(open_scenes(str(stored)), StoredScenes)  # the old form: a path given as the dataset
    # A name wins over a same-named folder (data make --out . writes its shards into ./rc-2/).
    monkeypatch.chdir(tmp_path)
    (tmp_path / "rc-2").mkdir()
    assert isinstance(open_scenes("rc-2"), GeneratedScenes)
    names = r"a dataset name \(rc-2, rc-4, rc-8, rc-v\) or the path of a stored dataset"
    with pytest.raises(DatasetError, match=f"^give {names}.*$"):
        open_scenes()
    with pytest.raises(DatasetError, match=f"give {names}.*, not both"):
        open_scenes("rc-2", path=stored)
    with pytest.raises(
        DatasetError, match=f"dataset 'rc-9' is neither a known name nor an existing path; give {names}"
    ):
        open_scenes("rc-9")
    with pytest.raises(DatasetError, match="seed must be an integer >= 0, got -1"):
        open_scenes("rc-2", seed=-1)


def test_a_truncated_shard_fails_when_the_source_opens(stored: Path, tmp_path: Path) -> None:
    import shutil

    shutil.copytree(stored.parent, tmp_path / "c")
    shard = tmp_path / "c" / "rc-2" / "test-000000.tar"
    shard.write_bytes(shard.read_bytes()[:-600])
    with pytest.raises(
        DatasetError, match=f"{shard}: shard is .* bytes, the dataset JSON says .* \\(truncated\\)"
    ):
        open_scenes(path=tmp_path / "c" / "rc-2.json")
