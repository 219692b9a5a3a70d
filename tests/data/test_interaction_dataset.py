"""``python -m scgan_zoo data interaction`` end to end on small written INTERACTION trees (raw recordings and the
challenge's CSVs): the INTERPRET layout's window counts, splits, targets, bad input, and a short fit and test."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from scgan_zoo.cli import main
from scgan_zoo.data.codec import SPLITS
from scgan_zoo.data.manifest import read_manifest
from tests.sources.interaction_fixtures import (
    PEDESTRIAN_HEADER,
    VEHICLE_HEADER,
    chain,
    drive,
    pedestrian_rows,
    roundabout,
    straight_road,
    vehicle_rows,
    write_csv,
)

REPO = Path(__file__).resolve().parents[2]
TINY = ["--raster_height", "32", "--raster_width", "32", "--raster_resolution", "2.0", "--raster_origin", "[6, 16]",
        "--field_height", "30", "--field_width", "20", "--field_resolution", "5.0", "--field_origin", "[10, 10]",
        "--max_neighbors", "4"]
RING = ("IN", "ENTRY", *[f"R{k}" for k in range(1, 8)], "EXIT", "OUT")

# recording -> [(first frame, frames, speed m/s)] of its cars around the roundabout; a parked car (0 m/s) and a
# pedestrian are context only
RECORDINGS = {"000": [(1, 60, 8.0), (20, 45, 6.0), (5, 30, 0.0)], "001": [(3, 80, 7.0), (10, 39, 9.0)],
              "002": [(1, 50, 5.0), (2, 41, 6.5)], "003": [(7, 70, 6.0)]}


def windows(frames: int, speed: float, stride: int = 1) -> int:
    """Samples of a car observed for ``frames`` steps in the 10 + 30 layout: every t_c with 9 steps before and
    30 after, every ``stride``-th, when it moves."""
    n = max(0, frames - 39)
    return 0 if speed < 1.0 else -(-n // stride)


@pytest.fixture(scope="module")
def raw_tree(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("interaction_raw")
    _, fx = roundabout(root / "maps" / "DR_TEST_Roundabout.osm")
    path = chain(fx, *RING)
    for number, cars in RECORDINGS.items():
        rows = []
        for k, (first, frames, speed) in enumerate(cars, start=1):
            rows += vehicle_rows(k, drive(path, speed, frames, start=3.0 * k), first_frame=first)
        folder = root / "recorded_trackfiles" / "DR_TEST_Roundabout"
        write_csv(folder / f"vehicle_tracks_{number}.csv", VEHICLE_HEADER, rows)
        ped = np.tile([[30.0, 10.0, 0.0, 1.2]], (50, 1))
        ped[:, 1] += 0.12 * np.arange(50)
        write_csv(folder / f"pedestrian_tracks_{number}.csv", PEDESTRIAN_HEADER, pedestrian_rows("P1", ped))
    return root


def convert(root: Path, out: Path, *extra: str) -> dict:
    main(["data", "interaction", "--root", str(root), "--out", str(out), *TINY, *extra])
    return read_manifest(out)


def refused(capsys: pytest.CaptureFixture, root: Path, out: Path, *extra: str) -> str:
    """The one-line error (stderr, exit status 2) of a conversion that must fail."""
    capsys.readouterr()
    with pytest.raises(SystemExit) as e:
        convert(root, out, *extra)
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("python -m scgan_zoo data interaction: error: ") and err.count("\n") == 1, err
    return err


def scenes_of(out: Path, split: str) -> list[str]:
    return [s for p in sorted((out / split).glob("shard-*.json")) for s in json.loads(p.read_text())["scenes"]]


@pytest.mark.parametrize("stride", [1, 7])
def test_raw_recordings_give_the_interpret_layouts_window_counts(raw_tree: Path, tmp_path: Path, stride: int) -> None:
    m = convert(raw_tree, tmp_path / "out", "--split", "hash", "--val_fraction", "0.25", "--test_fraction", "0.25",
                "--scenes_per_shard", "1", "--time_stride", str(stride))
    assert m["source"]["kind"] == "interaction" and m["source"]["scenes"] == 4
    layout = m["write_config"]["sample"]["time_layout"]
    assert layout == {"history_steps": 10, "history_dt": 0.1, "future_steps": 30, "future_dt": 0.1}
    assert m["source"]["maps"]["DR_TEST_Roundabout"]["lanes"] == 12
    expected = {f"DR_TEST_Roundabout/{n}": sum(windows(f, v, stride) for _, f, v in cars) for n, cars in RECORDINGS.items()}
    assert sorted(s for split in SPLITS for s in scenes_of(tmp_path / "out", split)) == sorted(expected)
    for split in SPLITS:
        assert m["splits"][split]["samples"] == sum(expected[s] for s in scenes_of(tmp_path / "out", split)), split
    assert [m["splits"][s]["scenes"] for s in SPLITS] == [2, 1, 1]
    assert m["splits"]["val"]["samples"] + m["splits"]["test"]["samples"] > 0


def test_targets_other_than_all_need_the_challenges_csvs(raw_tree: Path, tmp_path: Path,
                                                        capsys: pytest.CaptureFixture) -> None:
    assert "--targets scored needs the challenge's CSVs" in refused(capsys, raw_tree, tmp_path / "out", "--targets",
                                                                    "scored")


def _challenge_tree(root: Path) -> Path:
    _, fx = roundabout(root / "maps" / "DR_TEST_Roundabout.osm")
    path = chain(fx, *RING)
    for split, cases in (("train", 3), ("val", 2)):
        rows = []
        for case in range(1, cases + 1):
            for track, (start, frames, speed) in enumerate([(0.0, 40, 6.0), (20.0, 25, 7.0), (40.0, 40, 0.0)], 1):
                first = 1 if frames == 40 else 16
                rows += [[f"{case}.0", *r] for r in vehicle_rows(track, drive(path, speed, frames, start), first)]
            rows += [[f"{case}.0", *r, "", "", ""] for r in pedestrian_rows("P9", np.tile([[30.0, 8.0, 0, 0]], (40, 1)))]
        write_csv(root / split / f"DR_TEST_Roundabout_{split}.csv", ["case_id", *VEHICLE_HEADER], rows)
    return root


def test_challenge_cases_with_their_scored_vehicles(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    root = _challenge_tree(tmp_path / "challenge")
    m = convert(root, tmp_path / "out", "--targets", "scored", "--scenes_per_shard", "2")
    # one sample per case: the moving car observed over the whole case (the parked one is scored but does not move)
    assert {s: m["splits"][s]["samples"] for s in m["splits"]} == {"train": 3, "val": 2}
    assert scenes_of(tmp_path / "out", "val") == ["DR_TEST_Roundabout/val/1", "DR_TEST_Roundabout/val/2"]

    # a test (obs) file: a clear error; with --skip_bad skipped and recorded
    header = ["case_id", *VEHICLE_HEADER, "interesting_agent", "track_to_predict"]
    obs = write_csv(root / "test_single-agent" / "DR_TEST_Roundabout_obs.csv", header,
                    [["1", 1, f, 100 * f, "car", 30.0 - f, 2.0, -6.0, 0.0, 3.14, 4.5, 1.8, 1, 1] for f in range(1, 11)])
    err = refused(capsys, root, tmp_path / "out2", "--targets", "scored")
    assert str(obs) in err and "test (obs) file" in err and "does not support yet" in err
    m = convert(root, tmp_path / "out3", "--targets", "scored", "--skip_bad", "true")
    assert list(m["source"]["skipped_files"]) == [str(obs.relative_to(root))]
    assert m["splits"]["train"]["samples"] == 3
    obs.unlink()
    assert "only the challenge's test files mark a focal track" in refused(capsys, root, tmp_path / "out4", "--targets",
                                                                           "focal")


def test_a_location_without_its_map(raw_tree: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    lost = tmp_path / "tree"
    shutil.copytree(raw_tree, lost)
    _, fx = straight_road(tmp_path / "elsewhere.osm", broken=False)
    orphan = write_csv(lost / "recorded_trackfiles" / "DR_NOMAP" / "vehicle_tracks_000.csv", VEHICLE_HEADER,
                       vehicle_rows(1, drive(chain(fx, "E1a", "E1b"), 8.0, 50)))
    err = refused(capsys, lost, tmp_path / "out", "--scenes_per_shard", "4")
    assert str(orphan) in err and str(lost / "maps" / "DR_NOMAP.osm") in err
    m = convert(lost, tmp_path / "out2", "--scenes_per_shard", "4", "--skip_bad", "true")
    assert "DR_NOMAP" in next(iter(m["source"]["skipped_files"]))
    error = m["source"]["maps"]["DR_NOMAP"]["error"]
    assert error.startswith(str(orphan)) and error in err
    assert m["splits"]["train"]["samples"] == sum(windows(f, v) for cars in RECORDINGS.values() for _, f, v in cars)


def test_data_help_lists_interaction(capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit):
        main(["data", "--help"])
    assert "interaction" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["data", "interaction", "--help"])
    assert '.[interaction]' in capsys.readouterr().out


def test_fit_and_test_on_the_interpret_layout(raw_tree: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    data = tmp_path / "data"
    convert(raw_tree, data, "--split", "hash", "--val_fraction", "0.25", "--test_fraction", "0.25",
            "--scenes_per_shard", "1", "--time_stride", "5")
    cfg = yaml.safe_load((REPO / "configs" / "interaction.yaml").read_text())
    runs = tmp_path / "runs"
    cfg["trainer"] |= {"accelerator": "cpu", "max_steps": 2, "limit_val_batches": 1, "limit_test_batches": 1,
                       "num_sanity_val_steps": 0, "enable_progress_bar": False, "enable_model_summary": False,
                       "default_root_dir": str(runs), "strategy": "auto",
                       "logger": {"class_path": "lightning.pytorch.loggers.CSVLogger", "init_args": {"save_dir": str(runs)}},
                       "callbacks": [{"class_path": "lightning.pytorch.callbacks.ModelCheckpoint",
                                      "init_args": {"dirpath": str(runs / "ckpt"), "save_last": True}}]}
    cfg["model"]["init_args"]["model"]["init_args"] |= dict(
        noise_dim=4, generator_history_hidden=[16], generator_decoder_hidden=[32], critic_base_channels=4,
        critic_num_blocks=3, critic_state_channels=4)
    cfg["data"] |= {"root": str(data), "batch_size": 4, "num_workers": 0, "shuffle_buffer": 8}
    path = tmp_path / "interaction.yaml"
    path.write_text(yaml.safe_dump(cfg))
    main(["fit", "--config", str(path)])
    assert (runs / "ckpt" / "last.ckpt").is_file()
    main(["test", "--config", str(path), "--ckpt_path", str(runs / "ckpt" / "last.ckpt")])
    out = capsys.readouterr().out
    for key in ("test/min_ade_6", "test/miss_rate_6"):
        assert key in out, out[-3000:]
