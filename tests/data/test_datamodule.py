import json
import logging

import numpy as np
import pytest
import torch

from scgan_zoo.batch import Batch
from scgan_zoo.data import TrajectoryDataModule
from scgan_zoo.data.codec import encode_sample
from scgan_zoo.data.writer import write_shard
from scgan_zoo.schema import SCHEMA_VERSION
from tests.data._fake import FIELD, RASTER, fake_sample, write_fake_dataset


def keys_of(batches):
    return [(m["scene_id"], m["actor_id"]) for b in batches for m in b.meta]


@pytest.fixture
def dataset(tmp_path):
    write_fake_dataset(tmp_path, {"train": [6, 5, 7, 4], "val": [5, 4], "test": [3]})
    return tmp_path


def test_batch_layout_and_float_conversion(dataset):
    dm = TrajectoryDataModule(root=str(dataset), batch_size=4, num_workers=0, train_metric_data=True)
    batch = next(iter(dm.train_dataloader()))
    assert isinstance(batch, Batch) and len(batch) == 4
    assert batch.raster.shape == (4, 3, RASTER.height, RASTER.width) and batch.raster.dtype == torch.uint8
    assert batch.history.shape == (4, 5, 6) and batch.future.shape == (4, 8, 2)
    assert batch.neighbors.shape == (4, 2, 5, 6) and batch.neighbors_valid.dtype == torch.bool
    assert batch.drivable.dist.shape == (4, FIELD.height, FIELD.width) and batch.drivable.dist.dtype == torch.float16
    assert len(batch.drivable.wkb) == 4 and isinstance(batch.drivable.wkb[0], bytes) and len(batch.meta) == 4
    assert batch.raster_geometry == RASTER and batch.drivable.geometry == FIELD
    f = batch.to_float()
    assert f.raster.dtype == torch.float32 and 0 <= f.raster.min() and f.raster.max() <= 1
    assert torch.equal(f.raster * 255, batch.raster.float()) and f.drivable.dist.dtype == torch.float32
    assert f.to_float() is f  # already float: no copy


def test_training_batches_leave_the_metric_data_undecoded(dataset, monkeypatch):
    decoded: list[tuple[str, ...]] = []
    import scgan_zoo.data.stream as dmod

    real = dmod.decode_sample
    monkeypatch.setattr(dmod, "decode_sample", lambda raw, keys, *a: decoded.append(keys) or real(raw, keys, *a))
    dm = TrajectoryDataModule(root=str(dataset), batch_size=4, num_workers=0)
    train = next(iter(dm.train_dataloader()))
    assert train.drivable is None and len(train.meta) == 4
    assert all("drivable_dist.npy" not in keys for keys in decoded)
    assert train.to_float().raster.dtype == torch.float32
    val = next(iter(dm.val_dataloader()))  # evaluation batches keep everything the metrics read
    assert val.drivable.dist.shape[1:] == (FIELD.height, FIELD.width) and len(val.drivable.wkb) == len(val.meta)


def test_in_memory_training_gives_the_same_stream_and_reads_once(dataset, monkeypatch):
    def stream_keys(dm, epochs):
        loader = dm.train_dataloader()
        return [keys_of(list(loader)) for _ in range(epochs)]

    reference = stream_keys(TrajectoryDataModule(root=str(dataset), batch_size=3, num_workers=0), 3)
    import scgan_zoo.data.stream as dmod

    reads: list[str] = []
    real = dmod.wds.tariterators.tarfile_samples
    def counting(src, **kw):
        src = list(src)
        reads.extend(d["url"] for d in src)
        return real(iter(src), **kw)

    monkeypatch.setattr(dmod.wds.tariterators, "tarfile_samples", counting)
    dm = TrajectoryDataModule(root=str(dataset), batch_size=3, num_workers=2, in_memory=True)
    assert dm.train_dataloader().num_workers == 0  # decoded once, in this process
    assert stream_keys(dm, 3) == reference
    assert len(reads) == len(set(reads)) == 4  # every shard read once over three epochs


def test_training_epoch_length_and_ranks_in_step(dataset):
    dm = TrajectoryDataModule(root=str(dataset), batch_size=3, num_workers=0)
    streams = [dm.make_stream("train", train=True, rank=r, world_size=2) for r in range(2)]
    assert [len(s) for s in streams] == [22 // (2 * 3)] * 2
    assert [len(list(s)) for s in streams] == [3, 3]


@pytest.mark.parametrize("num_shards", [4, 1])  # by shard, and by sample when shards < slots
def test_two_ranks_see_disjoint_samples(tmp_path, num_shards):
    sizes = [6, 5, 7, 4][:num_shards] if num_shards > 1 else [12]
    write_fake_dataset(tmp_path, {"train": sizes, "val": sizes})
    dm = TrajectoryDataModule(root=str(tmp_path), batch_size=2, num_workers=0)
    for split, train in (("train", True), ("val", False)):
        seen = [keys_of(dm.make_stream(split, train, rank=r, world_size=2)) for r in range(2)]
        assert seen[0] and seen[1]
        assert not set(seen[0]) & set(seen[1])
        if not train:  # one evaluation pass covers every sample exactly once
            assert sorted(seen[0] + seen[1]) == sorted(set(seen[0]) | set(seen[1]))
            assert len(seen[0]) + len(seen[1]) == sum(sizes)


def test_eval_length_matches_batches(dataset):
    dm = TrajectoryDataModule(root=str(dataset), batch_size=2, num_workers=0)
    for r in range(2):
        s = dm.make_stream("val", train=False, rank=r, world_size=2)
        assert len(s) == len(list(s))


def test_workers_split_and_round_robin(dataset):
    dm = TrajectoryDataModule(root=str(dataset), batch_size=2, num_workers=2, epoch_batches=5)
    loader = dm.train_dataloader()
    batches = list(loader)
    assert len(batches) == len(loader) == 5
    keys = keys_of(batches)
    assert len(keys) == len(set(keys)) == 10  # no sample twice in an epoch of 10 < 22


def test_shuffle_deterministic_and_epochs_differ(dataset):
    def epoch_keys(seed):
        dm = TrajectoryDataModule(root=str(dataset), batch_size=2, num_workers=0, seed=seed, shuffle_buffer=8)
        loader = dm.train_dataloader()
        return keys_of(loader), keys_of(loader)

    a0, a1 = epoch_keys(0)
    b0, _ = epoch_keys(0)
    c0, _ = epoch_keys(1)
    assert a0 == b0 and a0 != a1 and a0 != c0


@pytest.mark.parametrize("num_workers", [0, 2])
def test_resume_continues_the_stream(dataset, num_workers):
    def loader():
        dm = TrajectoryDataModule(root=str(dataset), batch_size=2, num_workers=num_workers, epoch_batches=7)
        return dm.train_dataloader()

    full = loader()
    reference = keys_of(full) + keys_of(full)  # two epochs

    interrupted = loader()
    it = iter(interrupted)
    head = keys_of([next(it) for _ in range(3)])
    state = interrupted.state_dict()
    assert state == {"epoch": 0, "batches_consumed": 3}
    del it

    resumed = loader()
    resumed.load_state_dict(state)
    rest = keys_of(resumed) + keys_of(resumed)
    assert head + rest == reference


def test_corrupt_sample_and_shard_skipped_and_counted(dataset, caplog):
    # Truncate one shard in the middle of a member and replace another by garbage.
    shard = dataset / "val" / "shard-000000.tar"
    data = shard.read_bytes()
    shard.write_bytes(data[: len(data) // 2])
    (dataset / "val" / "shard-000001.tar").write_bytes(b"not a tar file at all" * 10)
    dm = TrajectoryDataModule(root=str(dataset), batch_size=2, num_workers=0)
    stream = dm.make_stream("val", train=False)
    with caplog.at_level(logging.WARNING):
        batches = list(stream)
    n = len(keys_of(batches))
    counts = stream.skip_counts()
    assert 0 < n < 5 and counts["damaged_shards"] == 2
    # Counted from the manifest, not "1 skipped": the truncation cut one member short (a corrupt sample),
    # the rest of both shards is lost.
    assert counts["samples_in_damaged_shards"] + counts["corrupt_samples"] == 9 - n
    assert "shard-000001.tar" in caplog.text and "4 lost" in caplog.text
    strict = TrajectoryDataModule(root=str(dataset), batch_size=2, num_workers=0, strict=True)
    with pytest.raises(ValueError, match=r"shard-00000[01]\.tar"):
        list(strict.make_stream("val", train=False))


def test_sample_with_candidate_rows_outside_its_table_skipped_or_strict_error(dataset, caplog):
    """Malformed kink arrays are corrupt data like any other: the sample is skipped (and counted), or
    with ``strict`` the error names its shard, key and field; the batch's other samples are kept."""
    shard = dataset / "val" / "shard-000000.tar"
    samples = [fake_sample("val0", a, 10) for a in range(5)]
    bad = samples[2]
    bad["drivable_kink_segments"] = np.full_like(bad["drivable_kink_segments"], len(bad["drivable_segments"]))
    write_shard(shard, (encode_sample(s) for s in samples))
    dm = TrajectoryDataModule(root=str(dataset), batch_size=2, num_workers=0)
    stream = dm.make_stream("val", train=False)
    with caplog.at_level(logging.WARNING):
        keys = keys_of(list(stream))
    bad_key = encode_sample(bad)["__key__"]
    assert len(keys) == 8 and stream.skip_counts()["corrupt_samples"] == 1
    assert ("val0", "2") not in keys and ("val0", "3") in keys
    assert bad_key in caplog.text and "drivable_kink_segments must hold" in caplog.text
    strict = TrajectoryDataModule(root=str(dataset), batch_size=2, num_workers=0, strict=True)
    with pytest.raises(ValueError, match=rf"shard-000000\.tar:{bad_key}: drivable_kink_segments must hold"):
        list(strict.make_stream("val", train=False))


def test_missing_and_incomplete_dataset_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="manifest.json"):
        TrajectoryDataModule(root=str(tmp_path / "nope")).train_dataloader()
    (tmp_path / "manifest.json").write_text('{"complete": false}')
    with pytest.raises(ValueError, match="did not finish"):
        TrajectoryDataModule(root=str(tmp_path)).train_dataloader()
    (tmp_path / "manifest.json").write_text('{"complete": true, "schema_version": 1}')
    with pytest.raises(ValueError, match=r"schema_version 1 is not readable \(this version reads 2, 3\); rebuild"):
        TrajectoryDataModule(root=str(tmp_path)).train_dataloader()


def test_a_missing_split_says_what_there_is_and_how_to_split_av2(tmp_path):
    import json

    m = write_fake_dataset(tmp_path, {"train": [3, 2]})
    m["source"] = {"kind": "av2"}
    (tmp_path / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(ValueError, match=r"split 'val' has no shards \(samples per split: \{'train': 5\}\).*--split hash"):
        TrajectoryDataModule(root=str(tmp_path)).val_dataloader()


def test_explicit_urls_with_brace_and_pipe(dataset):
    urls = f"pipe:cat {dataset}/train/shard-{{000000..000003}}.tar"
    dm = TrajectoryDataModule(root=None, train_urls=urls, val_urls=[str(dataset / "val" / "shard-000000.tar")],
                              batch_size=2, num_workers=0, epoch_batches=4)
    assert len(keys_of(dm.train_dataloader())) == 8
    assert len(keys_of(dm.val_dataloader())) == 5
    with pytest.raises(ValueError, match="epoch_batches"):
        TrajectoryDataModule(root=None, train_urls=urls, batch_size=2, num_workers=0).train_dataloader()


def test_disjoint_when_fewer_shards_than_slots_but_several(tmp_path):
    # 3 shards, 4 ranks: the by-sample split must see the shards in the same order on every slot.
    write_fake_dataset(tmp_path, {"train": [4, 5, 3]})
    dm = TrajectoryDataModule(root=str(tmp_path), batch_size=1, num_workers=0, epoch_batches=3, shuffle_buffer=1)
    seen = [keys_of(dm.make_stream("train", True, rank=r, world_size=4)) for r in range(4)]
    flat = [k for s in seen for k in s]
    assert len(flat) == len(set(flat)) == 12


def test_partial_epochs_advance_instead_of_replaying(dataset):
    dm = TrajectoryDataModule(root=str(dataset), batch_size=2, num_workers=0, epoch_batches=6)
    loader = dm.train_dataloader()

    def first_batches(n):
        it = iter(loader)
        return keys_of([next(it) for _ in range(n)])

    a, b = first_batches(2), first_batches(2)  # like limit_train_batches=2
    assert a != b and loader.state_dict() == {"epoch": 1, "batches_consumed": 2}
    fresh = TrajectoryDataModule(root=str(dataset), batch_size=2, num_workers=0, epoch_batches=6).train_dataloader()
    assert keys_of(fresh)[:4] == a  # epoch 0 of a fresh loader starts like the first partial pass


def test_prepare_data_resumes_an_interrupted_synthetic_generation(tmp_path, monkeypatch):
    import scgan_zoo.data.build as build

    calls = []
    monkeypatch.setattr(build, "write_synthetic_dataset", lambda root, cfg, progress=None: calls.append((root, cfg.scenes)))
    monkeypatch.setattr("scgan_zoo.data.datamodule.read_manifest", lambda root: {"schema_version": SCHEMA_VERSION})
    source = build.SynthDatasetConfig(scenes=3).source_info()
    (tmp_path / "manifest.json").write_text(json.dumps({"source": source, "complete": False}))
    TrajectoryDataModule(root=str(tmp_path), synthetic={"scenes": 3}).prepare_data()
    assert calls == [(tmp_path, 3)]
    (tmp_path / "manifest.json").write_text("{not json")
    with pytest.raises(ValueError, match="corrupt manifest"):
        TrajectoryDataModule(root=str(tmp_path), synthetic={"scenes": 3}).prepare_data()


def test_batch_carries_the_kink_cells_as_an_index_map(dataset):
    dm = TrajectoryDataModule(root=str(dataset), batch_size=4, num_workers=0)
    batch = next(iter(dm.val_dataloader()))
    d = batch.drivable.refinement
    assert batch.drivable.refined and d.kink_index.shape == (4, FIELD.height, FIELD.width)
    assert d.kink_segments.shape[0] == 4 and d.kink_segments.shape[2] == 4
    assert d.segments.shape[0] == 4 and d.segments.shape[2] == 9


def _write_val_shard_with(dataset, change) -> str:
    """Rewrite val shard 0 with sample 2 changed by ``change(sample)``; returns that sample's key."""
    samples = [fake_sample("val0", a, 10) for a in range(5)]
    change(samples[2])
    write_shard(dataset / "val" / "shard-000000.tar", (encode_sample(s) for s in samples))
    return encode_sample(samples[2])["__key__"]


def _set(key, value):
    def change(s):
        s[key] = value(s[key]) if callable(value) else value
    return change


@pytest.mark.parametrize(("change", "field", "message"), [
    (_set("future", lambda a: np.where(np.arange(8)[:, None] == 3, np.nan, a).astype(np.float32)), "future.npy", "2 non-finite values"),
    (_set("history", lambda a: a.astype(np.float64)), "history.npy", "dtype float64, expected float32"),
    (_set("neighbors", lambda a: a[:1]), "neighbors.npy", r"shape \[1, 5, 6\], expected \[2, 5, 6\]"),
    (_set("future_valid", lambda a: a[:6]), "future_valid.npy", r"shape \[6\], expected \[8\]"),
    (_set("raster", lambda a: a[:8]), "raster.png", r"shape \[8, 16, 3\], expected \[16, 16, 3\]"),
])
def test_wrong_dtype_shape_or_non_finite_sample_is_skipped_or_named(dataset, caplog, change, field, message):
    # The fake manifest gains the sample config a written dataset has (neighbour count, raster size).
    import json

    m = json.loads((dataset / "manifest.json").read_text())
    m["write_config"] = {"sample": {"max_neighbors": 2, "raster": RASTER.to_dict(), "drivable_field": FIELD.to_dict()}}
    (dataset / "manifest.json").write_text(json.dumps(m))
    bad_key = _write_val_shard_with(dataset, change)
    dm = TrajectoryDataModule(root=str(dataset), batch_size=2, num_workers=0)
    with caplog.at_level(logging.WARNING):
        batches = list(dm.val_dataloader())
    assert len(keys_of(batches)) == 8 and ("val0", "2") not in keys_of(batches)  # the batch survives, one sample less
    assert f"{bad_key}: {field}" in caplog.text
    assert "skipped 1 corrupt samples" in caplog.text
    strict = TrajectoryDataModule(root=str(dataset), batch_size=2, num_workers=0, strict=True)
    with pytest.raises(ValueError, match=rf"shard-000000\.tar:{bad_key}: {field}: {message}"):
        list(strict.make_stream("val", train=False))


def test_skips_are_counted_over_workers_and_reported_once_per_pass(dataset, caplog):
    for i in range(2):  # one corrupt sample in each val shard: two workers, one each
        samples = [fake_sample(f"val{i}", a, 10) for a in range(5 - i)]
        samples[1]["future"] = np.full((8, 2), np.nan, np.float32)
        write_shard(dataset / "val" / f"shard-00000{i}.tar", (encode_sample(s) for s in samples))
    dm = TrajectoryDataModule(root=str(dataset), batch_size=2, num_workers=2)
    with caplog.at_level(logging.WARNING):
        n = len(keys_of(list(dm.val_dataloader())))
    assert n == 7
    summaries = [r.getMessage() for r in caplog.records if r.getMessage().startswith("split 'val'")]
    assert summaries == ["split 'val': skipped 2 corrupt samples and 0 samples of 0 damaged shards in this pass "
                         "(see the warnings above for which; strict=True stops at the first)"]


def test_strict_error_is_one_message_not_a_tuple(dataset):
    (dataset / "val" / "shard-000001.tar").write_bytes(b"not a tar file at all" * 10)
    strict = TrajectoryDataModule(root=str(dataset), batch_size=2, num_workers=0, strict=True)
    with pytest.raises(ValueError) as err:
        list(strict.make_stream("val", train=False))
    text = str(err.value)
    assert "shard-000001.tar" in text and "('" not in text and text.count("shard-000001.tar") == 1


@pytest.mark.parametrize(("option", "value"), [("batch_size", 0), ("batch_size", -1), ("eval_batch_size", 0),
                                               ("num_workers", -1), ("epoch_batches", 0)])
def test_bad_loader_sizes_fail_at_construction(dataset, option, value):
    with pytest.raises(ValueError, match=f"{option} must be an integer"):
        TrajectoryDataModule(root=str(dataset), **{option: value})


def test_a_damaged_shard_is_counted_once_when_every_slot_reads_it(tmp_path, caplog):
    # One shard, two workers: by-sample mode, both read the whole shard; its loss is counted once.
    write_fake_dataset(tmp_path, {"val": [5]})
    shard = tmp_path / "val" / "shard-000000.tar"
    data = shard.read_bytes()
    shard.write_bytes(data[: len(data) // 2])
    dm = TrajectoryDataModule(root=str(tmp_path), batch_size=2, num_workers=2)
    with caplog.at_level(logging.WARNING):
        n = len(keys_of(list(dm.val_dataloader())))
    counts = dm.val_dataloader().dataset.skip_counts()
    assert counts["damaged_shards"] == 1
    assert counts["samples_in_damaged_shards"] + counts["corrupt_samples"] == 5 - n


def test_in_memory_counts_bad_data_in_every_pass_and_logs_it_once(dataset, caplog):
    samples = [fake_sample("train0", a, 10) for a in range(6)]
    samples[1]["future"] = np.full((8, 2), np.nan, np.float32)
    write_shard(dataset / "train" / "shard-000000.tar", (encode_sample(s) for s in samples))
    dm = TrajectoryDataModule(root=str(dataset), batch_size=3, num_workers=0, in_memory=True, epoch_batches=14)
    loader = dm.train_dataloader()
    with caplog.at_level(logging.WARNING):
        for _ in range(3):
            list(loader)
            assert loader.dataset.skip_counts()["corrupt_samples"] == 1  # once per pass (42 samples: 2 rounds of the data)
    assert caplog.text.count("skipping corrupt sample") == 1


def test_an_empty_drivable_region_is_a_valid_sample():
    # Empty regions are stored as a field of +inf (the off-road metrics leave their actor out).
    from scgan_zoo.schema import check_sample_arrays

    check_sample_arrays({"drivable_dist": np.full((3, 3), np.inf, np.float16)})
    for bad in (np.float16(np.nan), -np.inf):
        field = np.zeros((3, 3), np.float16)
        field[1, 1] = bad
        with pytest.raises(ValueError, match="drivable_dist.npy: 1 non-finite"):
            check_sample_arrays({"drivable_dist": field})
    mixed = np.zeros((3, 3), np.float16)
    mixed[0, 0] = np.inf
    with pytest.raises(ValueError, match="non-finite"):
        check_sample_arrays({"drivable_dist": mixed})


def test_skip_counts_follow_the_loaders_start_method(dataset):
    from scgan_zoo.data.stream import ResumableLoader

    (dataset / "val" / "shard-000001.tar").write_bytes(b"garbage" * 50)
    stream = TrajectoryDataModule(root=str(dataset), batch_size=2, num_workers=1).make_stream("val", train=False)
    loader = ResumableLoader(stream, num_workers=1, multiprocessing_context="spawn")
    assert len(keys_of(list(loader))) == 5
    assert loader.dataset.skip_counts()["damaged_shards"] == 1
