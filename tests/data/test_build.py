"""Dataset writing end to end: synthetic and Argoverse 2 builders, shards, manifest, resume."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tarfile
import textwrap
from pathlib import Path

import numpy as np
import pytest
import webdataset as wds

import scgan_zoo.data.writer as writer
from scgan_zoo.data import TrajectoryDataModule
from scgan_zoo.data.build import (
    Av2DatasetConfig,
    SynthDatasetConfig,
    av2_splits,
    write_av2_dataset,
    write_synthetic_dataset,
)
from scgan_zoo.data.codec import SPLITS, decode_sample
from scgan_zoo.data.manifest import read_manifest
from scgan_zoo.schema import KEYS, METRIC_KEYS, SCHEMA_VERSION, TRAINING_KEYS
from scgan_zoo.sources.argoverse2 import ScenarioError, read_scenario, total_counts

REPO = Path(__file__).resolve().parents[2]

TINY_GEOMETRY = dict(
    raster_height=32, raster_width=32, raster_resolution=2.0, raster_origin=(6, 16),
    field_height=30, field_width=20, field_resolution=5.0, field_origin=(10, 10), max_neighbors=4,
)
TINY_WORLD = {"num_vehicles": [3, 5], "num_pedestrians": [0, 1], "num_cyclists": [0, 0], "num_steps": 70}


def synth_config(**kwargs) -> SynthDatasetConfig:
    base = dict(scenes=5, seed=3, val_fraction=0.2, test_fraction=0.2, scenes_per_shard=1, time_stride=10,
                world=dict(TINY_WORLD), **TINY_GEOMETRY)
    return SynthDatasetConfig(**{**base, **kwargs})


def av2_config(**kwargs) -> Av2DatasetConfig:
    return Av2DatasetConfig(**{**dict(scenes_per_shard=1, time_stride=10, **TINY_GEOMETRY), **kwargs})


def read_split(root: Path, split: str) -> list[dict]:
    """Every decoded sample of a split, in shard order, straight from the tars (no datamodule); the metric
    keys where the manifest says the split has them."""
    urls = sorted(str(p) for p in (root / split).glob("shard-*.tar"))
    keys = KEYS if read_manifest(root)["splits"][split].get("metric_data", True) else TRAINING_KEYS
    return [decode_sample(r, keys) for r in wds.tariterators.tarfile_samples({"url": u} for u in urls)]


def shard_bytes(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("shard-*.tar"))}


def leftovers(root: Path) -> list[Path]:
    return sorted(p for p in root.rglob("*") if p.name.endswith(".tmp"))


@pytest.fixture(scope="module")
def synth_reference(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("synth_ref")
    write_synthetic_dataset(out, synth_config())
    return out


# ----------------------------------------------------------------------------- synthetic
def test_train_shards_are_lean_unless_asked(synth_reference: Path, tmp_path: Path) -> None:
    m = read_manifest(synth_reference)
    assert [m["splits"][s]["metric_data"] for s in SPLITS] == [False, True, True]
    raw = next(wds.tariterators.tarfile_samples({"url": str(p)} for p in sorted((synth_reference / "train").glob("*.tar"))))
    assert not set(METRIC_KEYS) & set(raw) and set(TRAINING_KEYS) <= set(raw)
    assert all(s["meta"]["drivable_status"] == "not_written" for s in read_split(synth_reference, "train"))
    assert all("drivable" in s for s in read_split(synth_reference, "val"))
    full = write_synthetic_dataset(tmp_path / "full", synth_config(train_metric_data=True))
    assert full["splits"]["train"]["metric_data"] is True
    lean, fat = read_split(synth_reference, "train"), read_split(tmp_path / "full", "train")
    assert [s["__key__"] for s in lean] == [s["__key__"] for s in fat]  # the same samples, without the keys
    for a, b in zip(lean, fat, strict=True):
        for k in ("history", "future", "neighbors", "raster"):
            assert np.array_equal(a[k], b[k]), k
    def train_bytes(root: Path) -> int:
        return sum(p.stat().st_size for p in (root / "train").glob("*.tar"))
    assert train_bytes(synth_reference) < 0.5 * train_bytes(tmp_path / "full")
    # what needs the keys says so; prediction on the lean split does not need them
    lean_dm = TrajectoryDataModule(root=str(synth_reference), batch_size=4, num_workers=0, predict_split="train")
    with pytest.raises(ValueError, match="split 'train' of .* written without the drivable regions"):
        lean_dm._loader("train", train=False)
    with pytest.raises(ValueError, match="train_metric_data=True asks for them"):
        TrajectoryDataModule(root=str(synth_reference), batch_size=4, num_workers=0, train_metric_data=True).train_dataloader()
    assert next(iter(lean_dm.predict_dataloader())).drivable is None
    # val and test are written the same either way
    assert shard_bytes(synth_reference).keys() == shard_bytes(tmp_path / "full").keys()
    for split in ("val", "test"):
        for p in (synth_reference / split).glob("*.tar"):
            assert p.read_bytes() == (tmp_path / "full" / split / p.name).read_bytes()


def test_manifest_counts_equal_shard_contents_and_splits_are_by_scene(synth_reference: Path) -> None:
    m = read_manifest(synth_reference)
    assert [m["splits"][s]["scenes"] for s in SPLITS] == [3, 1, 1]
    scenes_of = {}
    for split in SPLITS:
        info = m["splits"][split]
        samples = read_split(synth_reference, split)
        assert info["samples"] == len(samples) == sum(s["samples"] for s in info["shards"]) > 0
        for shard in info["shards"]:  # per-shard counts too
            per_shard = sum(1 for _ in wds.tariterators.tarfile_samples([{"url": str(synth_reference / split / shard["name"])}]))
            assert per_shard == shard["samples"]
        assert sum(info["drivable_status"].values()) == info["samples"]
        scenes_of[split] = {s["meta"]["scene_id"] for s in samples}
        assert len(scenes_of[split]) == info["scenes"]
        # The datamodule's evaluation pass reads the same samples (a prediction pass on the lean train split).
        dm = TrajectoryDataModule(root=str(synth_reference), batch_size=7, num_workers=0)
        loader = dm._loader(split, train=False, metrics=split != "train")
        got = [(mm["scene_id"], mm["actor_id"], mm["timestep"]) for b in loader for mm in b.meta]
        assert got == [(s["meta"]["scene_id"], s["meta"]["actor_id"], s["meta"]["timestep"]) for s in samples]
    assert not scenes_of["train"] & scenes_of["val"] and not scenes_of["train"] & scenes_of["test"]
    assert not scenes_of["val"] & scenes_of["test"]


def test_same_seed_same_bytes_other_seed_differs(synth_reference: Path, tmp_path: Path) -> None:
    write_synthetic_dataset(tmp_path / "again", synth_config())
    assert shard_bytes(tmp_path / "again") == shard_bytes(synth_reference)
    write_synthetic_dataset(tmp_path / "other", synth_config(seed=4))
    assert shard_bytes(tmp_path / "other") != shard_bytes(synth_reference)


def test_process_pool_gives_the_same_shards(synth_reference: Path, tmp_path: Path) -> None:
    m = write_synthetic_dataset(tmp_path, synth_config(workers=2))
    assert shard_bytes(tmp_path) == shard_bytes(synth_reference)
    assert m["splits"] == read_manifest(synth_reference)["splits"]


def _stats(root: Path) -> dict[str, tuple[int, int]]:
    return {str(p.relative_to(root)): (p.stat().st_ino, p.stat().st_mtime_ns) for p in sorted(root.rglob("shard-*"))}


def test_exception_mid_shard_leaves_no_half_tar_and_resume_finishes(
    synth_reference: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    ref_manifest = read_manifest(synth_reference)
    first = ref_manifest["splits"]["train"]["shards"][0]["samples"]
    calls = {"n": 0}
    real_encode = writer.encode_sample

    def failing_encode(sample, *a, **k):
        calls["n"] += 1
        if calls["n"] == first + 2:  # two samples into the second train shard
            raise KeyboardInterrupt("simulated kill")
        return real_encode(sample, *a, **k)

    monkeypatch.setattr(writer, "encode_sample", failing_encode)
    with pytest.raises(KeyboardInterrupt):
        write_synthetic_dataset(tmp_path, synth_config())
    monkeypatch.setattr(writer, "encode_sample", real_encode)

    assert leftovers(tmp_path) == []
    assert sorted(p.name for p in (tmp_path / "train").iterdir()) == ["shard-000000.json", "shard-000000.tar"]
    with pytest.raises(ValueError, match="did not finish"):
        read_manifest(tmp_path)
    before = _stats(tmp_path)

    m = write_synthetic_dataset(tmp_path, synth_config())
    after = _stats(tmp_path)
    assert all(after[k] == v for k, v in before.items())  # finished shards untouched
    assert shard_bytes(tmp_path) == shard_bytes(synth_reference)
    assert m["splits"] == ref_manifest["splits"]


def test_sigkill_mid_shard_resume_removes_temp_and_finishes(synth_reference: Path, tmp_path: Path) -> None:
    """A real SIGKILL (no ``finally``) leaves a temp tar; the rerun removes it and writes what is missing."""
    splits = read_manifest(synth_reference)["splits"]
    # write order: train/shard-000000 and val/shard-000000 (measured for the size estimate), then the rest
    first = splits["train"]["shards"][0]["samples"] + splits["val"]["shards"][0]["samples"]
    script = textwrap.dedent(f"""
        import os, signal
        from pathlib import Path
        import scgan_zoo.data.writer as writer
        from tests.data.test_build import synth_config
        from scgan_zoo.data.build import write_synthetic_dataset
        real, n = writer.encode_sample, [0]
        def encode(s, *a, **k):
            n[0] += 1
            if n[0] == {first + 2}:
                os.kill(os.getpid(), signal.SIGKILL)
            return real(s, *a, **k)
        writer.encode_sample = encode
        write_synthetic_dataset(Path({str(tmp_path)!r}), synth_config())
    """)
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.run([sys.executable, "-c", script], cwd=REPO, env=env, capture_output=True, text=True)
    assert proc.returncode == -9, proc.stderr
    stale = leftovers(tmp_path)
    assert [p.parent.name for p in stale] == ["train"] and ".shard-000001.tar." in stale[0].name
    assert not (tmp_path / "train" / "shard-000001.tar").exists()  # never under the final name

    before = _stats(tmp_path)
    write_synthetic_dataset(tmp_path, synth_config())
    assert leftovers(tmp_path) == []
    after = _stats(tmp_path)
    assert all(after[k] == v for k, v in before.items())
    assert shard_bytes(tmp_path) == shard_bytes(synth_reference)


def test_rerun_with_other_config_into_same_folder_errors(synth_reference: Path, tmp_path: Path) -> None:
    write_synthetic_dataset(tmp_path, synth_config(scenes=3))
    with pytest.raises(ValueError, match="different source/config"):
        write_synthetic_dataset(tmp_path, synth_config(scenes=3, raster_height=40))
    with pytest.raises(ValueError, match="different source/config"):
        write_synthetic_dataset(tmp_path, synth_config(scenes=3, seed=9))
    read_manifest(tmp_path)  # the finished dataset is left intact


def _members(root: Path) -> dict[str, dict[str, bytes]]:
    """Every shard's members (``key.ext`` -> bytes)."""
    out = {}
    for path in sorted(root.rglob("shard-*.tar")):
        with tarfile.open(path) as tar:
            out[str(path.relative_to(root))] = {m.name: tar.extractfile(m).read() for m in tar.getmembers()}
    return out


def test_the_oracle_adds_only_its_keys_to_val_and_test(synth_reference: Path, tmp_path: Path) -> None:
    plain = write_synthetic_dataset(tmp_path / "plain", synth_config(oracle_futures=0))
    with_oracle, without = _members(synth_reference), _members(tmp_path / "plain")
    assert with_oracle.keys() == without.keys()
    for shard, members in with_oracle.items():
        added = set(members) - set(without[shard])
        assert set(without[shard]) <= set(members)
        assert all(members[k] == v for k, v in without[shard].items()), shard  # the logged scenes: same bytes
        samples = {k.split(".")[0] for k in members}
        if shard.startswith("train"):
            assert not added
        else:  # every val/test sample, and only the oracle's two keys
            assert {k.split(".", 1)[1] for k in added} == {"oracle_futures.npy", "oracle_weights.npy"}
            assert len(added) == 2 * len(samples)
    for split in ("train",):  # whole files too, where nothing is added
        for p in (synth_reference / split).glob("*.tar"):
            assert p.read_bytes() == (tmp_path / "plain" / split / p.name).read_bytes()
    m = read_manifest(synth_reference)
    assert m["source"]["oracle"] == {"futures": 32, "candidates": 256, "splits": ["val", "test"]}
    assert plain["source"]["oracle"] is None and m["schema_version"] == SCHEMA_VERSION
    for s in read_split(synth_reference, "val"):
        J = len(s["oracle_weights"])
        assert s["oracle_futures"].shape == (J, 8, 2) and 1 <= J <= 32
        assert abs(float(s["oracle_weights"].sum()) - 1.0) < 1e-5
        # the oracle's futures lie around the logged one (same frame, same time layout)
        assert np.linalg.norm(s["oracle_futures"] - s["future"], axis=-1).max(axis=-1).min() < 2.0


def test_a_dataset_of_the_previous_schema_version_still_loads(tmp_path: Path, capsys) -> None:
    root = tmp_path / "old"
    cfg = dict(scenes=3, oracle_futures=0)
    write_synthetic_dataset(root, synth_config(**cfg))
    manifest = json.loads((root / "manifest.json").read_text())
    (root / "manifest.json").write_text(json.dumps({**manifest, "schema_version": 2}))  # written before the oracle
    assert read_manifest(root)["schema_version"] == 2
    before = shard_bytes(root)
    dm = TrajectoryDataModule(root=str(root), batch_size=4, num_workers=0,
                              synthetic={**synth_config(**cfg).__dict__, "oracle_futures": 32})
    dm.prepare_data()  # used as it is, with a note on how to get the current version
    assert "schema version 2" in capsys.readouterr().out and shard_bytes(root) == before
    batches = list(dm.val_dataloader())
    assert batches and all(b.oracle_futures is None and b.drivable is not None for b in batches)


def test_validation_on_the_synthetic_data_logs_the_oracle_columns(synth_reference: Path) -> None:
    from lightning.pytorch import Trainer

    from scgan_zoo.metrics import oracle_metrics
    from scgan_zoo.tasks import ForecastEvaluation

    dm = TrajectoryDataModule(root=str(synth_reference), batch_size=8, num_workers=0)
    batches = list(dm.val_dataloader())
    assert all(b.oracle_futures is not None for b in batches)
    task = ForecastEvaluation("constant_velocity")
    trainer = Trainer(accelerator="cpu", devices=1, logger=False, enable_checkpointing=False, enable_progress_bar=False,
                      enable_model_summary=False)
    (logged,) = trainer.validate(task, datamodule=dm, verbose=False)
    reference = oracle_metrics()  # the same columns fed by hand with the task's (deterministic) samples
    for b in batches:
        reference.update(task.model.generator(b.to_float(), num_samples=20), b)
    for name, value in reference.compute().items():
        assert logged[f"val/{name}"] == pytest.approx(float(value), rel=1e-5), name
    assert 0.0 <= logged["val/oracle_coverage20"] <= 1.0 and 0.0 <= logged["val/oracle_precision20"] <= 1.0
    assert logged["val/oracle_min20_avg"] <= logged["val/oracle_mean3_avg"]


# ----------------------------------------------------------------------------- Argoverse 2
@pytest.fixture
def av2_root(av2_sample: Path, tmp_path: Path):
    """A tmp root for `_link_tree` and the sample's scenario folders: ``(root, [folders])``."""
    folders = sorted(p for p in av2_sample.iterdir() if p.is_dir())
    assert len(folders) == 3
    return tmp_path / "root", folders


def test_av2_hash_split_one_scene_each_and_repairs_counted(av2_sample: Path, tmp_path: Path) -> None:
    m = write_av2_dataset(av2_sample, tmp_path, av2_config(split="hash", val_fraction=0.34, test_fraction=0.33))
    reports = [read_scenario(p)[1] for p in sorted(av2_sample.iterdir()) if p.is_dir()]
    seen: dict[str, str] = {}
    for split in SPLITS:
        info = m["splits"][split]
        samples = read_split(tmp_path, split)
        assert info["scenes"] == 1 and info["samples"] == len(samples) > 0 and info["skipped_scenes"] == []
        for s in samples:
            assert seen.setdefault(s["meta"]["scene_id"], split) == split
            assert s["meta"]["source"] == "av2" and s["raster"].shape == (32, 32, 3)
    assert len(seen) == 3
    # Repair counts of the three splits add up to the reader's own reports.
    summed: dict[str, int] = {}
    for split in SPLITS:
        for k, v in m["splits"][split]["repairs"].items():
            summed[k] = summed.get(k, 0) + v
    expected = {k: v for k, v in total_counts(reports).items() if k != "scenarios"}
    assert summed == expected and summed["map.dangling_successors"] > 0


def test_av2_process_pool_gives_the_same_shards(av2_sample: Path, tmp_path: Path) -> None:
    serial = write_av2_dataset(av2_sample, tmp_path / "serial", av2_config(split="hash", time_stride=20))
    pooled = write_av2_dataset(av2_sample, tmp_path / "pool", av2_config(split="hash", time_stride=20, workers=2))
    assert shard_bytes(tmp_path / "pool") == shard_bytes(tmp_path / "serial")
    assert pooled["splits"] == serial["splits"]


def _link_tree(root: Path, layout: dict[str, list[Path]]) -> None:
    """``root/<sub>/<scenario id>/`` folders whose files are symlinks to the sample's.

    (The files, not the folders: `find_scenarios` uses ``Path.rglob``, which does not descend
    into symlinked directories on Python < 3.13.)
    """
    for sub, folders in layout.items():
        for f in folders:
            (root / sub / f.name).mkdir(parents=True)
            for file in f.iterdir():
                (root / sub / f.name / file.name).symlink_to(file)


def test_av2_by_folder_split(av2_root) -> None:
    root, folders = av2_root
    _link_tree(root, {"train": [folders[0]], "val": [folders[1]], "misc": [folders[2]]})
    m = write_av2_dataset(root, root.parent / "out", av2_config(split="by_folder"))
    assert set(m["splits"]) == {"train", "val"}  # "misc" falls to default_split = train
    got = {split: {s["meta"]["scene_id"] for s in read_split(root.parent / "out", split)} for split in m["splits"]}
    assert got == {"train": {folders[0].name, folders[2].name}, "val": {folders[1].name}}


@pytest.mark.parametrize("targets, min_category", [("scored", 2), ("focal", 3)])
def test_av2_targets_restrict_samples(av2_sample: Path, tmp_path: Path, targets: str, min_category: int) -> None:
    by_scene = {}
    for p in sorted(q for q in av2_sample.iterdir() if q.is_dir()):
        tracks = read_scenario(p)[0].tracks
        by_scene[p.name] = {tracks.ids[i]: int(tracks.categories[i]) for i in range(tracks.num_actors)}
    all_m = write_av2_dataset(av2_sample, tmp_path / "all", av2_config(split="hash"))
    m = write_av2_dataset(av2_sample, tmp_path / targets, av2_config(split="hash", targets=targets))
    metas = [s["meta"] for split in SPLITS for s in read_split(tmp_path / targets, split)]
    assert metas and all(by_scene[mm["scene_id"]][mm["actor_id"]] >= min_category for mm in metas)
    all_metas = [s["meta"] for split in SPLITS for s in read_split(tmp_path / "all", split)]
    assert any(by_scene[mm["scene_id"]][mm["actor_id"]] < min_category for mm in all_metas)
    n_all = sum(v["samples"] for v in all_m["splits"].values())
    assert sum(v["samples"] for v in m["splits"].values()) == len(metas) < n_all
    if targets == "focal":
        assert {(mm["scene_id"], mm["actor_id"]) for mm in metas} <= {
            (sid, a) for sid, cats in by_scene.items() for a, c in cats.items() if c == 3
        }
    with pytest.raises(ValueError, match="targets"):
        av2_config(targets="everyone").sample_config()


def test_av2_corrupt_scenario_skipped_or_named(av2_root) -> None:
    root, folders = av2_root
    _link_tree(root, {"train": folders})
    broken = root / "train" / "ffffffff-broken"
    broken.mkdir()
    (broken / "scenario_ffffffff-broken.parquet").write_bytes(b"PAR1 this is not a parquet file")
    real_map = next(folders[0].glob("log_map_archive_*.json"))
    (broken / "log_map_archive_ffffffff-broken.json").symlink_to(real_map)

    m = write_av2_dataset(root, root.parent / "skip", av2_config(split="by_folder", skip_bad=True))
    info = m["splits"]["train"]
    assert info["scenes"] == 3 and len(info["skipped_scenes"]) == 1
    assert info["skipped_scenes"][0]["ref"].endswith("scenario_ffffffff-broken.parquet")
    assert "scenario_ffffffff-broken.parquet" in info["skipped_scenes"][0]["error"]
    assert {s["meta"]["scene_id"] for s in read_split(root.parent / "skip", "train")} == {f.name for f in folders}

    clean = root.parent / "clean"
    _link_tree(clean, {"train": folders})
    ref = write_av2_dataset(clean, root.parent / "clean_out", av2_config(split="by_folder"))
    assert info["samples"] == ref["splits"]["train"]["samples"]

    out = root.parent / "strict"
    with pytest.raises(ScenarioError, match="scenario_ffffffff-broken.parquet"):
        write_av2_dataset(root, out, av2_config(split="by_folder"))
    assert leftovers(out) == [] and not (out / "train" / "shard-000003.tar").exists()
    with pytest.raises(ValueError, match="did not finish"):
        read_manifest(out)


def test_av2_by_folder_root_is_a_split_folder(av2_root) -> None:
    root, folders = av2_root
    _link_tree(root, {"val": folders[:2]})
    assert {k: len(v) for k, v in av2_splits(root / "val", av2_config(split="by_folder")).items()} == {"val": 2}


def test_skip_bad_covers_sample_building(synth_reference: Path, tmp_path: Path, monkeypatch) -> None:
    from scgan_zoo.data.samples import SampleBuilder

    real_build = SampleBuilder.build

    def flaky(self, actor, t, metric_data=True):
        if actor == 0:
            raise FloatingPointError("broken geometry")
        return real_build(self, actor, t, metric_data)

    monkeypatch.setattr(SampleBuilder, "build", flaky)
    with pytest.raises(RuntimeError, match=r"synth-\d+ .*actor .*step .*broken geometry"):
        write_synthetic_dataset(tmp_path / "strict", synth_config())
    assert not leftovers(tmp_path / "strict")
    m = write_dataset_skip_bad(tmp_path / "skip")
    skipped = [s for split in m["splits"].values() for s in split["skipped_samples"]]
    assert skipped and all(s["error"] == "broken geometry" for s in skipped)
    ref = read_manifest(synth_reference)
    assert sum(v["samples"] for v in m["splits"].values()) + len(skipped) == sum(
        v["samples"] for v in ref["splits"].values())


def write_dataset_skip_bad(out: Path) -> dict:
    """The synthetic reference dataset written with ``skip_bad`` (the synthetic builder has no such flag)."""
    from scgan_zoo.data.build import SyntheticSceneLoader, split_counts
    from scgan_zoo.data.manifest import WriteConfig
    from scgan_zoo.data.writer import write_dataset

    cfg = synth_config()
    n_train, n_val, _ = split_counts(cfg.scenes, cfg.val_fraction, cfg.test_fraction)
    idx = list(range(cfg.scenes))
    refs = {"train": idx[:n_train], "val": idx[n_train:n_train + n_val], "test": idx[n_train + n_val:]}
    wc = WriteConfig(sample=cfg.sample_config(), scenes_per_shard=cfg.scenes_per_shard,
                     time_stride=cfg.time_stride, skip_bad=True)
    return write_dataset(out, refs, SyntheticSceneLoader(cfg.seed, cfg.world), wc, {"kind": "test"})


def test_split_scene_counts_replace_the_fractions() -> None:
    from scgan_zoo.data.build import split_counts, synthetic_splits

    by_fraction = synthetic_splits(SynthDatasetConfig(scenes=48))
    assert [len(by_fraction[s]) for s in SPLITS] == [38, 5, 5]
    # more test scenes by count, after the same train and val scenes (the tables' larger test split)
    by_count = synthetic_splits(SynthDatasetConfig(scenes=48 + 100, val_scenes=5, test_scenes=105))
    assert by_count["train"] == by_fraction["train"] and by_count["val"] == by_fraction["val"]
    assert by_count["test"] == list(range(43, 148))
    # ... while a larger test fraction takes scenes from train
    bigger = synthetic_splits(SynthDatasetConfig(scenes=48, test_fraction=0.5))
    assert len(bigger["test"]) == 24 and len(bigger["train"]) == 19
    assert split_counts(10, 0.1, 0.1, test_scenes=0) == (9, 1, 0)
    with pytest.raises(ValueError, match="no training scene"):
        split_counts(10, 0.1, 0.1, val_scenes=2, test_scenes=8)
    with pytest.raises(ValueError, match="test_scenes"):
        split_counts(10, 0.1, 0.1, test_scenes=-1)
    # the manifest records the counts only where they are set (datasets split by fraction keep their manifests)
    assert "test_scenes" not in SynthDatasetConfig(scenes=48).source_info()
    assert SynthDatasetConfig(scenes=60, test_scenes=17).source_info()["test_scenes"] == 17


def test_av2_list_split_names_the_scenarios_of_each_split(av2_sample: Path, tmp_path: Path) -> None:
    """``--split list`` (through the command line): every split holds exactly the scenarios it names (ids or
    their first characters), a scenario named nowhere is not converted, and the manifest records the lists."""
    from scgan_zoo.cli import main

    ids = sorted(p.name for p in av2_sample.iterdir() if p.is_dir())
    out = tmp_path / "listed"
    main(["data", "av2", "--root", str(av2_sample), "--out", str(out), "--split", "list", "--split_scenarios",
          json.dumps({"train": [ids[2][:8]], "test": [ids[0]]}), "--scenes_per_shard", "1", "--time_stride", "20",
          *[f"--{k}={json.dumps(list(v)) if isinstance(v, tuple) else v}" for k, v in TINY_GEOMETRY.items()]])
    m = read_manifest(out)
    assert set(m["splits"]) == {"train", "test"} and m["source"]["scenarios"] == 2
    assert m["source"]["split_scenarios"] == {"train": [ids[2]], "test": [ids[0]]}
    for split, want in (("train", ids[2]), ("test", ids[0])):
        samples = read_split(out, split)
        assert samples and {s["meta"]["scene_id"] for s in samples} == {want}
        assert m["splits"][split]["samples"] == len(samples)


def test_av2_list_split_refuses_bad_names(tmp_path: Path) -> None:
    from scgan_zoo.data.build import listed_splits

    paths = [tmp_path / i / f"scenario_{i}.parquet" for i in ("aa11", "aa22", "bb33")]
    assert listed_splits(tmp_path, paths, {"val": ["bb"], "train": ["aa2", "aa11"]}) == {
        "val": [paths[2]], "train": [paths[1], paths[0]]}
    for bad, match in (({"train": ["aa"]}, r"split_scenarios\.train: 'aa' matches 2 scenarios \(aa11, aa22\)"),
                       ({"test": ["cc"]}, r"split_scenarios\.test: 'cc' matches no scenario"),
                       ({"test": [""]}, "matches no scenario"),
                       ({"train": ["aa11"], "val": ["aa1"]}, "scenario aa11 is named in both train and val"),
                       ({"holdout": ["bb"]}, "split 'holdout' is none of"),
                       ({}, "needs the scenario ids of each split"), (None, "needs the scenario ids")):
        with pytest.raises(ValueError, match=match):
            listed_splits(tmp_path, paths, bad)
