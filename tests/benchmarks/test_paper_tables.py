"""benchmarks/paper_tables.py: seed aggregation, CSV layout, learning-rate pairs (no training here)."""

from __future__ import annotations

import argparse
import csv
import importlib.util
import io
import json
import math
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("paper_tables", REPO / "benchmarks" / "paper_tables.py")
paper_tables = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(paper_tables)


def record(model: str, seed: int, l2: float, lrs=(2e-4, 5e-4)) -> dict:
    metrics = {k: l2 for k, _ in paper_tables.COLUMNS}
    return {"model": model, "seed": seed, "metrics": metrics, "task": "TrajectoryGAN", "config": f"configs/models/{model}.yaml",
            "learning_rates": {"generator": lrs[0], "critic": lrs[1]}, "generator_steps": 10, "training_batches": 30,
            "batch_size": 4, "data_root": "d", "cli_args": ["--model.init_args.x", "1"],
            "data_counts": {"train": {"scenes": 1, "samples": 5}, "test": {"scenes": 1, "samples": 3}}}


def test_mean_and_sample_std_over_seeds(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    runs.mkdir()
    for seed, l2 in enumerate((1.0, 2.0, 4.0)):
        (runs / f"scgan.seed{seed}.json").write_text(json.dumps(record("scgan", seed, l2)))
    (runs / "gan_no_scene.seed0.json").write_text(json.dumps(record("gan_no_scene", 0, 3.0)))
    results = paper_tables.collect(tmp_path)
    agg = results["scgan"]
    assert agg["seeds"] == [0, 1, 2]
    assert agg["metrics"]["l2_mean3_avg"] == pytest.approx(7 / 3)
    assert agg["metrics_std"]["l2_mean3_avg"] == pytest.approx(math.sqrt(((1 - 7 / 3) ** 2 + (2 - 7 / 3) ** 2 + (4 - 7 / 3) ** 2) / 2))
    assert math.isnan(results["gan_no_scene"]["metrics_std"]["l2_mean3_avg"])
    rows = list(csv.DictReader(io.StringIO(paper_tables.csv_table(["gan_no_scene", "scgan"], results))))
    assert [r["model"] for r in rows] == ["gan_no_scene", "scgan"]
    assert float(rows[1]["l2_mean3_avg"]) == pytest.approx(7 / 3, rel=1e-5) and rows[1]["seeds"] == "0 1 2"
    assert float(rows[1]["l2_mean3_avg_std"]) == pytest.approx(agg["metrics_std"]["l2_mean3_avg"], rel=1e-5)
    assert (rows[1]["generator_lr"], rows[1]["critic_lr"]) == ("0.0002", "0.0005")
    md = paper_tables.markdown_table("T", ["constant_velocity", "scgan"], results)
    assert "2.333 ± 1.528" in md and "| Constant velocity | n/a" in md


def test_learning_rate_pairs() -> None:
    assert paper_tables.parse_lr_pair("5e-4") == (5e-4, 5e-4)
    assert paper_tables.parse_lr_pair("1e-4,3e-4") == (1e-4, 3e-4)
    with pytest.raises(argparse.ArgumentTypeError):
        paper_tables.parse_lr_pair("0,1e-4")
    assert paper_tables.lr_tag((2e-4, 5e-4)) == "lr0.0002_0.0005"


def test_every_table_has_the_constant_velocity_row() -> None:
    assert all(models[0] == "constant_velocity" for _, models in paper_tables.TABLES.values())


def test_claims_compare_means_and_say_what_has_not_run() -> None:
    results = {m: paper_tables.aggregate([record(m, 0, v)]) for m, v in
               (("scgan", 1.0), ("gan_concat_scene", 3.0), ("constant_velocity", 2.0))}
    rows = {c["claim"]: c for c in paper_tables.claims(results)}
    ord_claim = rows["SC-GAN ord_mean3_avg <= 0.5 x GAN-concat-scene's"]
    assert ord_claim["holds"] is True and ord_claim["ratio"] == pytest.approx(1 / 3)
    assert rows["GAN-concat-scene l2_min20_avg < constant velocity's"]["holds"] is False
    assert rows["SC-GAN-l2 l2_min20_avg <= 0.6 x its own l2_mean3_avg"]["holds"] is None
    assert "not run" in paper_tables.claims_markdown(list(rows.values()))


def test_only_seeds_picks_from_the_seeds_of_each_model() -> None:
    opts = argparse.Namespace(seeds=3, multi_seed=["scgan"], only_seeds=None)
    assert paper_tables.seeds_to_run("scgan", opts) == [0, 1, 2]
    assert paper_tables.seeds_to_run("gan_no_scene", opts) == [0]
    opts.only_seeds = [2]
    assert paper_tables.seeds_to_run("scgan", opts) == [2]
    assert paper_tables.seeds_to_run("gan_no_scene", opts) == []


class _FakeTrainer:
    """Records `fit` calls and writes a checkpoint file where `save_checkpoint` is asked to."""

    def __init__(self) -> None:
        self.resumed_from: list[str | None] = []

    def fit(self, model, datamodule=None, ckpt_path=None) -> None:
        self.resumed_from.append(ckpt_path)

    def save_checkpoint(self, path) -> None:
        Path(path).write_bytes(b"weights")


def test_fit_resumable_resumes_only_its_own_checkpoints(tmp_path: Path) -> None:
    cli = argparse.Namespace(trainer=_FakeTrainer(), model=None, datamodule=None)
    args, work = ["--seed_everything", "0"], tmp_path / "run"
    work.mkdir()
    paper_tables.fit_resumable(cli, args, work, "run")  # fresh: stamped, fitted from scratch, final written
    assert json.loads((work / "args.json").read_text()) == args
    assert paper_tables.final_checkpoint(work, args).read_bytes() == b"weights"
    assert not list(work.glob("*.tmp"))
    (work / "last.ckpt").write_bytes(b"mid-run")
    paper_tables.fit_resumable(cli, args, work, "run")  # same arguments: resumed
    assert cli.trainer.resumed_from == [None, str(work / "last.ckpt")]
    assert paper_tables.final_checkpoint(work, ["--seed_everything", "1"]) != paper_tables.final_checkpoint(work, args)
    with pytest.raises(SystemExit, match="other arguments"):
        paper_tables.fit_resumable(cli, ["--seed_everything", "1"], work, "run")
    (work / "args.json").unlink()
    with pytest.raises(SystemExit, match="no args.json"):  # cannot be checked: refused, not resumed
        paper_tables.fit_resumable(cli, args, work, "run")
    assert len(cli.trainer.resumed_from) == 2


def test_best_seed_competes_every_seed_and_refuses_a_lost_winner(tmp_path: Path) -> None:
    ckpt = tmp_path / "seed1.ckpt"
    ckpt.write_bytes(b"weights")
    runs = [{**record("gan_concat_scene", s, 2.0), "val_metrics": {"l2_mean3_avg": v}, "checkpoint": c}
            for s, v, c in ((0, 1.5, str(tmp_path / "gone.ckpt")), (1, 1.8, str(ckpt)), (2, math.nan, str(ckpt)))]
    # seed 0 wins on validation but its file is gone: an error naming it, not seed 1 exported as "best"
    with pytest.raises(SystemExit, match="seed 0 is the best.*gone"):
        paper_tables.best_seed(runs, "l2_mean3_avg", tmp_path)
    runs[0]["val_metrics"]["l2_mean3_avg"] = 1.9
    compared, best = paper_tables.best_seed(runs, "l2_mean3_avg", tmp_path)
    assert best["seed"] == 1 and [r["seed"] for r in compared] == [0, 1]  # the NaN run does not compete
    with pytest.raises(SystemExit, match="no finished, trained run .* under .*scgan.seed"):
        paper_tables.best_seed(runs[2:], "l2_mean3_avg", tmp_path / "scgan.seed*.json")


def test_export_best_without_finished_runs_names_the_model(tmp_path: Path) -> None:
    (tmp_path / "runs").mkdir()
    opts = argparse.Namespace(select_metric="l2_mean3_avg")
    with pytest.raises(SystemExit, match=r"no finished, trained run .* under .*scgan_l2\.seed\*\.json"):
        paper_tables.export_best("scgan_l2", opts, tmp_path, "tag")
