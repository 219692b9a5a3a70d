"""Window batches (``batch_by="window"``): a training batch is whole windows, every sample once per epoch."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import pytest

from scgan_zoo.data.build import EthUcyDatasetConfig, write_eth_ucy_dataset
from scgan_zoo.data.datamodule import TrajectoryDataModule
from scgan_zoo.data.stream import ShardStream, samples_of

# (first frame index, last frame index) of each pedestrian; frames 10 apart: windows of 2 to 5 pedestrians
SPANS = [(0, 39), (0, 39), (5, 30), (10, 39), (0, 25)]


def _file(path: Path, spans: list[tuple[int, int]], shift: float) -> None:
    rows = [f"{10 * k}\t{p + 1}\t{shift + 0.4 * k + 0.1 * p:.2f}\t{float(p) - 0.05 * k:.2f}"
            for k in range(40) for p, (a, b) in enumerate(spans) if a <= k <= b]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(rows) + "\n")


@pytest.fixture(scope="module")
def windows_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    raw = tmp_path_factory.mktemp("raw")
    for split in ("train", "val", "test"):
        _file(raw / split / f"{split}_a.txt", SPANS, 0.0)
        _file(raw / split / f"{split}_b.txt", SPANS[:4], 3.0)  # another shard, other window sizes
    out = tmp_path_factory.mktemp("data") / "windows"
    write_eth_ucy_dataset(raw, out, EthUcyDatasetConfig(max_neighbors=4))
    return out


def shard_windows(root: Path) -> Counter[str]:
    """Samples per window of the train split, read from the shards' meta.json (independently of the stream)."""
    counts: Counter[str] = Counter()
    for shard in sorted((root / "train").glob("*.tar")):
        for raw in samples_of(str(shard), None):
            counts[json.loads(raw["meta.json"])["window"]] += 1
    return counts


@pytest.mark.parametrize("in_memory", [False, True])
def test_a_window_batch_holds_whole_windows_and_an_epoch_every_sample_at_most_once(windows_dataset: Path,
                                                                                    in_memory: bool):
    expected = shard_windows(windows_dataset)
    assert len(expected) == 42 and len(set(expected.values())) >= 3  # windows of several sizes
    # 10 batches of 4 windows: with a shuffle buffer of 2 windows the epoch's 40 come from one pass (the
    # stream cycles, and a buffer reaching into the next pass would repeat windows, as it repeats samples)
    dm = TrajectoryDataModule(root=str(windows_dataset), batch_size=4, num_workers=0, shuffle_buffer=2,
                              batch_by="window", in_memory=in_memory)
    loader = dm.train_dataloader()
    assert len(loader) == 42 // 4
    for _epoch in range(2):  # the in-memory cache serves the second
        seen: Counter[str] = Counter()
        keys: list[str] = []
        for batch in loader:
            in_batch = Counter(m["window"] for m in batch.meta)
            assert len(in_batch) == 4  # batch_size counts windows
            for w, n in in_batch.items():
                assert n == expected[w]  # the whole window, not split across batches
                assert seen[w] == 0
                seen[w] += n
            keys += [f"{m['window']}/{m['actor_id']}" for m in batch.meta]
            assert batch.window_index(by="test").tolist() == [list(in_batch).index(m["window"]) for m in batch.meta]
        assert len(seen) == 40 and all(seen[w] == expected[w] for w in seen)
        assert len(keys) == len(set(keys)) == sum(seen.values())


def test_sample_batches_are_unchanged_and_split_windows(windows_dataset: Path):
    dm = TrajectoryDataModule(root=str(windows_dataset), batch_size=7, num_workers=0, shuffle_buffer=50)
    batches = list(dm.train_dataloader())
    assert {len(b) for b in batches} == {7}
    assert len(batches) == sum(shard_windows(windows_dataset).values()) // 7


def test_window_batches_resume_after_the_consumed_windows(windows_dataset: Path):
    def stream() -> ShardStream:
        return TrajectoryDataModule(root=str(windows_dataset), batch_size=2, num_workers=0, shuffle_buffer=50,
                                    batch_by="window").make_stream("train", train=True)

    full = [[m["window"] for m in b.meta] for b in stream()]
    resumed = stream()
    resumed.skip_batches = 3
    assert [[m["window"] for m in b.meta] for b in resumed] == full[3:]


def test_window_batches_need_windowed_samples(windows_dataset: Path, tmp_path: Path):
    from scgan_zoo.data.stream import window_of

    with pytest.raises(ValueError, match='no meta\\["window"\\]'):
        window_of({"__key__": "k", "meta.json": b'{"scene_id": "s"}'})
    with pytest.raises(ValueError, match="batch_by"):
        TrajectoryDataModule(root=str(windows_dataset), batch_by="windows")
