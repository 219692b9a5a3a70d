"""ETH/UCY: the reader's errors name file and line, and the converter makes the Social-GAN windows."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from scgan_zoo.cli import main
from scgan_zoo.data.build import EthUcyDatasetConfig, write_eth_ucy_dataset
from scgan_zoo.data.datamodule import TrajectoryDataModule
from scgan_zoo.data.windows import WindowSampleBuilder
from scgan_zoo.schema import ETH_UCY_LAYOUT
from scgan_zoo.sources.eth_ucy import EthUcyError, read_eth_ucy


def _write(path: Path, rows: list[str]) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(rows) + "\n")
    return path


def _walkers(n_frames: int = 24, peds: int = 3, start: int = 0) -> list[str]:
    """``peds`` pedestrians walking +x at 1.25 m/s (0.5 m per 0.4 s), 1 m apart, over ``n_frames`` frames."""
    return [f"{start + 10 * k}\t{p + 1}\t{0.5 * k:.2f}\t{float(p):.2f}" for k in range(n_frames) for p in range(peds)]


@pytest.mark.parametrize(("bad", "line", "message"), [
    ("20\t1\tx\t0.0", 7, "non-numeric field"),
    ("20\t1\t0.0", 7, "expected 4 fields"),
    ("0\t9\t0.0\t0.0", 7, "must be sorted by frame"),
    ("10\t1\t9.0\t9.0", 7, "a second row for pedestrian 1 at frame 10"),
    ("15\t7\t0.0\t0.0", 7, "not on the 10-frame grid"),
])
def test_bad_lines_are_named_with_file_and_line(tmp_path: Path, bad: str, line: int, message: str) -> None:
    rows = _walkers(n_frames=2) + [bad] + _walkers(n_frames=1, start=20)  # lines 1-6, 7, 8-10
    path = _write(tmp_path / "bad.txt", rows)
    with pytest.raises(EthUcyError, match=rf"bad.txt:{line}: .*{message}"):
        read_eth_ucy(path)
    scene, report = read_eth_ucy(path, skip_bad=True)  # dropped and counted instead
    assert sum(report.dropped.values()) == 1 and scene.tracks.valid.sum() == 9


def test_a_gap_is_an_error_or_splits_the_track(tmp_path: Path) -> None:
    rows = ["0\t1\t0.0\t0.0", "10\t1\t0.5\t0.0", "10\t2\t5.0\t5.0", "30\t1\t1.5\t0.0", "40\t1\t2.0\t0.0"]
    path = _write(tmp_path / "gap.txt", rows)
    with pytest.raises(EthUcyError, match=r"gap.txt:4: pedestrian 1 reappears at frame 30 after a gap"):
        read_eth_ucy(path)
    scene, report = read_eth_ucy(path, skip_bad=True)
    assert scene.tracks.ids == ["1", "1#1", "2"] and report.dropped["gap"] == 1
    assert scene.tracks.valid.sum(axis=1).tolist() == [2, 2, 1] and scene.tracks.num_steps == 5


def test_windows_hold_the_layout_and_derive_states_from_the_past_only(tmp_path: Path) -> None:
    scene, _ = read_eth_ucy(_write(tmp_path / "walk.txt", _walkers(n_frames=22)))
    cfg = EthUcyDatasetConfig(max_neighbors=4).sample_config()
    builder = WindowSampleBuilder(scene, cfg)
    targets = builder.targets()
    assert len(targets) == 3 * 3  # 22 frames: windows at t_c = 7, 8, 9, three pedestrians each
    s = builder.build(*targets[0])
    assert s["history"].shape == (8, 6) and s["future"].shape == (12, 2) and s["meta"]["window"] == "walk:7"
    # Walking +x at 1.25 m/s: heading 0, speed 1.25, the future straight ahead 0.5 m per step.
    np.testing.assert_allclose(s["history"][:, 2], 1.25, atol=1e-5)
    np.testing.assert_allclose(s["future"], np.stack([0.5 * np.arange(1, 13), np.zeros(12)], -1), atol=1e-5)
    assert s["neighbors_valid"].sum(axis=1).tolist() == [8, 8, 0, 0]  # the window's two other agents
    # A turn after t_c changes the future, not the history (no smoothing across t_c).
    turned = read_eth_ucy(_write(tmp_path / "turn.txt", [r if int(r.split()[0]) <= 70 else
                                 "\t".join([*r.split()[:3], str(float(r.split()[3]) + 3.0)]) for r in _walkers(22)]))[0]
    t = WindowSampleBuilder(turned, cfg).build(*targets[0])
    np.testing.assert_array_equal(t["history"], s["history"])
    assert not np.allclose(t["future"], s["future"])
    assert s["raster"].max() == 0 and s["drivable"].is_empty and np.isinf(s["drivable_dist"]).all()


def _independent_window_count(path: Path, seq_len: int = 20) -> tuple[int, int]:
    """Windows with >= 2 pedestrians present in all their frames, and those pedestrians, counted the
    Social-GAN way: over runs of ``seq_len`` consecutive distinct frames of the file."""
    data = np.loadtxt(path)
    frames = np.unique(data[:, 0])
    windows = peds = 0
    for i in range(len(frames) - seq_len + 1):
        sel = np.isin(data[:, 0], frames[i : i + seq_len])
        ids, counts = np.unique(data[sel, 1], return_counts=True)
        n = int((counts == seq_len).sum())
        if n >= 2:
            windows, peds = windows + 1, peds + n
    return windows, peds


def test_window_counts_match_an_independent_count(eth_ucy: Path, tmp_path: Path) -> None:
    src = eth_ucy / "zara1" / "val" / "crowds_zara03_val.txt"
    root = tmp_path / "scene"
    (root / "test").mkdir(parents=True)
    (root / "test" / src.name).write_bytes(src.read_bytes())
    manifest = write_eth_ucy_dataset(root, tmp_path / "out", EthUcyDatasetConfig())
    windows, peds = _independent_window_count(src)
    assert manifest["splits"]["test"]["samples"] == peds
    dm = TrajectoryDataModule(root=str(tmp_path / "out"), batch_size=64, num_workers=0)
    metas = [m for b in dm._loader("test", train=False) for m in b.meta]
    assert len({m["window"] for m in metas}) == windows and len(metas) == peds
    batch = next(iter(dm._loader("test", train=False)))
    assert batch.time_layout == ETH_UCY_LAYOUT and batch.history.shape[1:] == (8, 6) and batch.future.shape[1] == 12


def test_data_ethucy_converts_every_scene_folder(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    for scene in ("a", "b"):
        for split, start in (("train", 0), ("val", 1000), ("test", 2000)):
            _write(tmp_path / "raw" / scene / split / f"{split}.txt", _walkers(n_frames=21, start=start))
    main(["data", "ethucy", "--root", str(tmp_path / "raw"), "--out", str(tmp_path / "out"), "--max_neighbors", "2"])
    out = capsys.readouterr().out
    for scene in ("a", "b"):
        dm = TrajectoryDataModule(root=str(tmp_path / "out" / scene), batch_size=8, num_workers=0)
        assert sum(len(b) for b in dm._loader("val", train=False)) == 2 * 3 and f"out/{scene}" in out
