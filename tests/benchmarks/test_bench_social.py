"""benchmarks/bench_social.py --mode fit on a tiny windowed dataset: the record's budget arithmetic, the reference
path trains the same parameters, and a Social-LSTM run at batches of pedestrians."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from benchmarks import bench_social
from scgan_zoo.data.build import EthUcyDatasetConfig, write_eth_ucy_dataset


@pytest.fixture(scope="module")
def tiny_windows(tmp_path_factory: pytest.TempPathFactory) -> Path:
    raw = tmp_path_factory.mktemp("bench_social_raw")
    for split in ("train", "val", "test"):
        (raw / split).mkdir()
        rows = [f"{10 * k}\t{p + 1}\t{0.4 * k + 0.3 * p:.2f}\t{float(p) + 0.02 * k:.2f}"
                for k in range(24) for p in range(3)]
        (raw / split / f"{split}.txt").write_text("\n".join(rows) + "\n")
    out = tmp_path_factory.mktemp("bench_social") / "data"
    write_eth_ucy_dataset(raw, out, EthUcyDatasetConfig(max_neighbors=3))
    return out


def options(data: Path, **kw) -> argparse.Namespace:
    base = {"data": str(data), "model": "social_gan_20vp20_released", "config": None, "batch_by": "window",
            "batch_size": 2, "batches": 2, "shuffle_buffer": 4, "threads": 1, "references": None,
            "budget_iterations": 9012, "profile": False}
    return argparse.Namespace(**{**base, **kw})


def test_fit_mode_times_the_training_iteration_and_its_reference(tiny_windows: Path):
    r = bench_social.fit_report(options(tiny_windows))
    assert (r["train_windows"], r["train_samples"]) == (5, 15)  # 24 frames: 5 windows of 3 pedestrians
    assert r["samples_per_batch"] == [6, 6] and r["pedestrians_per_window"] == 3.0
    assert r["budget_iterations_at_this_batch"] == 9012 * 64 // 2  # batches of 2 windows
    zoo, ref = r["zoo"], r["per_sample_encoding"]
    assert len(zoo["s_per_iteration_each"]) == 2 and zoo["s_per_iteration"] == zoo["s_per_iteration_each"][1]
    assert zoo["cpu_s_per_iteration"] == zoo["cpu_s_per_iteration_each"][1] > 0
    hours = zoo["cpu_s_per_iteration"] * 9012 * 64 / 2 / 3600  # from the CPU time (one thread)
    assert zoo["budget_core_hours"] == pytest.approx(hours, rel=1e-2, abs=0.01)  # the seconds are rounded
    assert ref["max_parameter_difference"] < 1e-5  # the per-sample path trains the same function


def test_fit_mode_of_social_lstm_counts_the_budget_in_pedestrians(tiny_windows: Path):
    r = bench_social.fit_report(options(tiny_windows, model="social_lstm", batch_by="sample", batch_size=4,
                                        references=[]))
    assert r["samples_per_batch"] == [4, 4]
    assert r["budget_iterations_at_this_batch"] == round(9012 * 64 * 3.0 / 4)  # as many windows of 3 pedestrians
