"""`ensure_synthetic_dataset` / `prepare_data`: reuse, resume or regenerate the synthetic dataset at a root."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import scgan_zoo.sources.synthetic as synthetic
from scgan_zoo.data import TrajectoryDataModule
from scgan_zoo.data.build import write_synthetic_dataset
from scgan_zoo.data.datamodule import dataset_sample_properties
from scgan_zoo.data.prepare import ensure_synthetic_dataset, foreign_entries, synthetic_dataset_state
from scgan_zoo.sources.synthetic import WORLD_VERSION, SyntheticWorldConfig
from tests.data.test_build import TINY_WORLD, shard_bytes, synth_config

OTHER_WORLD = {**TINY_WORLD, "num_vehicles": [4, 6]}


def cfg(world=TINY_WORLD, **kwargs):
    return synth_config(scenes=3, oracle_futures=0, world=dict(world), **kwargs)


def manifest(root: Path) -> dict:
    return json.loads((root / "manifest.json").read_text())


def leftovers(root: Path) -> list[str]:
    return sorted(p.name for p in root.parent.iterdir() if p.name.startswith(f".{root.name}."))


@pytest.fixture(scope="module")
def written(tmp_path_factory) -> dict[str, Path]:
    """Reference datasets of the two worlds, written directly."""
    out = tmp_path_factory.mktemp("prepare_ref")
    refs = {"tiny": out / "tiny", "other": out / "other"}
    write_synthetic_dataset(refs["tiny"], cfg())
    write_synthetic_dataset(refs["other"], cfg(OTHER_WORLD))
    return refs


def copy_of(src: Path, dst: Path) -> Path:
    import shutil

    shutil.copytree(src, dst)
    return dst


def test_the_manifest_records_the_world_version_and_the_whole_world_config(written):
    source = manifest(written["tiny"])["source"]
    assert source["world_version"] == WORLD_VERSION and source["world"] == TINY_WORLD
    assert source["world_config"] == SyntheticWorldConfig(**TINY_WORLD).to_dict()
    assert source["world_config"]["num_vehicles"] == [3, 5] and source["world_config"]["lane_width"] == [3.2, 3.8]


def test_a_dataset_of_the_asked_world_is_reused_as_it_is(written, tmp_path):
    root = copy_of(written["tiny"], tmp_path / "ds")
    before = shard_bytes(root)
    assert ensure_synthetic_dataset(root, cfg(), say=lambda m: None) == "current"
    assert shard_bytes(root) == before and leftovers(root) == []


def test_an_unfinished_dataset_of_the_asked_world_is_finished_in_place(written, tmp_path):
    root = copy_of(written["tiny"], tmp_path / "ds")
    (root / "train" / "shard-000000.json").unlink()
    (root / "manifest.json").write_text(json.dumps({**manifest(root), "complete": False}))
    assert ensure_synthetic_dataset(root, cfg(), say=lambda m: None) == "current"
    assert manifest(root)["complete"] and shard_bytes(root) == shard_bytes(written["tiny"])


@pytest.mark.parametrize("change", ["world_config", "world_version", "unversioned"])
def test_a_dataset_of_another_world_is_regenerated_and_swapped_in(written, tmp_path, monkeypatch, change):
    root = copy_of(written["tiny"], tmp_path / "ds")
    asked, expect = cfg(), written["tiny"]
    if change == "world_config":
        asked, expect = cfg(OTHER_WORLD), written["other"]
    elif change == "world_version":
        monkeypatch.setattr(synthetic, "WORLD_VERSION", WORLD_VERSION + 1)
    else:  # a manifest written before world versions were recorded
        m = manifest(root)
        for k in ("world_version", "world_config"):
            del m["source"][k]
        (root / "manifest.json").write_text(json.dumps(m))
    messages = []
    state, why = synthetic_dataset_state(root, asked)
    assert state == "stale" and why is not None
    assert {"world_config": "num_vehicles", "world_version": f"version {WORLD_VERSION}",
            "unversioned": "no world version"}[change] in why
    assert ensure_synthetic_dataset(root, asked, say=messages.append) == "stale"
    assert any("another world" in m for m in messages)
    m = manifest(root)
    assert m["complete"] and m["source"]["world_config"] == asked.source_info()["world_config"]
    assert m["source"]["world_version"] == asked.source_info()["world_version"]
    assert shard_bytes(root) == shard_bytes(expect)  # the world only (same seeds), so the same bytes
    assert leftovers(root) == [] and foreign_entries(root) == []
    assert ensure_synthetic_dataset(root, asked, say=lambda m: None) == "current"


def test_a_world_option_the_manifest_does_not_name_counts_as_at_its_default(written, tmp_path):
    root = copy_of(written["tiny"], tmp_path / "ds")
    m = manifest(root)
    del m["source"]["world_config"]["red_light_probability"]  # as written before that option existed (added off)
    (root / "manifest.json").write_text(json.dumps(m))
    assert synthetic_dataset_state(root, cfg({**TINY_WORLD, "red_light_probability": 0.0})) == ("current", None)
    # the version 3 default has red lights on: not the world the manifest's writer made
    state, why = synthetic_dataset_state(root, cfg())
    assert state == "stale" and "red_light_probability" in why


def test_user_files_beside_a_stale_dataset_stop_it_before_any_work(written, tmp_path):
    root = copy_of(written["tiny"], tmp_path / "ds")
    (root / "notes.txt").write_text("mine")
    (root / "train" / "extra.tar").write_bytes(b"x")
    before = shard_bytes(root)
    with pytest.raises(ValueError, match=r"notes\.txt.*not removed|not part of a scgan_zoo dataset"):
        ensure_synthetic_dataset(root, cfg(OTHER_WORLD), say=lambda m: None)
    assert shard_bytes(root) == before and (root / "notes.txt").read_text() == "mine" and leftovers(root) == []
    assert [p.name for p in foreign_entries(root)] == ["notes.txt", "extra.tar"]


def test_foreign_and_corrupt_manifests_are_refused_naming_the_file(tmp_path):
    root = tmp_path / "ds"
    root.mkdir()
    path = root / "manifest.json"
    for text, why in (('{"complete": true, "splits": {}}', "not a scgan_zoo dataset manifest"),
                      ("[1, 2]", "not a scgan_zoo dataset manifest"), ("{not json", "corrupt manifest")):
        path.write_text(text)
        with pytest.raises(ValueError, match=rf"{path}: {why}"):
            ensure_synthetic_dataset(root, cfg(), say=lambda m: None)
        assert path.read_text() == text and sorted(p.name for p in root.iterdir()) == ["manifest.json"]


def test_a_dataset_of_another_source_is_used_when_complete_and_refused_when_not(tmp_path):
    root = tmp_path / "ds"
    root.mkdir()
    (root / "manifest.json").write_text(json.dumps({"source": {"kind": "av2"}, "complete": True}))
    assert ensure_synthetic_dataset(root, cfg(), say=lambda m: None) == "other_source"
    assert sorted(p.name for p in root.iterdir()) == ["manifest.json"]
    (root / "manifest.json").write_text(json.dumps({"source": {"kind": "av2"}, "complete": False}))
    with pytest.raises(ValueError, match=rf"{root / 'manifest.json'}: an unfinished av2 dataset"):
        ensure_synthetic_dataset(root, cfg(), say=lambda m: None)


def test_a_regeneration_stopped_midway_resumes_and_swaps(written, tmp_path):
    root = copy_of(written["tiny"], tmp_path / "ds")
    staging = copy_of(written["other"], tmp_path / ".ds.regenerating")  # a staging copy, one shard short
    (staging / "val" / "shard-000000.tar").unlink()
    (staging / "manifest.json").write_text(json.dumps({**manifest(staging), "complete": False}))
    assert ensure_synthetic_dataset(root, cfg(OTHER_WORLD), say=lambda m: None) == "stale"
    assert shard_bytes(root) == shard_bytes(written["other"]) and leftovers(root) == []
    # killed between the two renames: the old one moved aside, the new one not yet in place
    root2 = tmp_path / "ds2"
    copy_of(written["other"], tmp_path / ".ds2.regenerating")
    copy_of(written["tiny"], tmp_path / ".ds2.replaced")
    assert ensure_synthetic_dataset(root2, cfg(OTHER_WORLD), say=lambda m: None) == "current"
    assert shard_bytes(root2) == shard_bytes(written["other"]) and leftovers(root2) == []


def test_prepare_data_regenerates_and_the_geometry_is_the_asked_one(written, tmp_path, capsys):
    root = copy_of(written["tiny"], tmp_path / "ds")
    asked = {**cfg(OTHER_WORLD).__dict__, "raster_height": 16, "raster_width": 16, "raster_origin": (4, 8)}
    raster, _ = dataset_sample_properties(root, asked)
    assert (raster.height, raster.width) == (16, 16)  # of the dataset prepare_data is about to write
    assert dataset_sample_properties(root, cfg().__dict__)[0].height == 32  # the one there
    TrajectoryDataModule(root=str(root), synthetic=asked).prepare_data()
    assert "another world" in capsys.readouterr().out
    m = manifest(root)
    assert m["source"]["world"] == OTHER_WORLD and m["write_config"]["sample"]["raster"]["height"] == 16
