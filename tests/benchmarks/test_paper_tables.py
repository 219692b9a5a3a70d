"""benchmarks/paper_tables.py: learning-rate pairs, the seeds to run, the best seed's export (no training here)."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import pytest

from benchmarks import paper_tables
from tests.benchmarks._records import record


def test_learning_rate_pairs() -> None:
    assert paper_tables.parse_lr_pair("5e-4") == (5e-4, 5e-4)
    assert paper_tables.parse_lr_pair("1e-4,3e-4") == (1e-4, 3e-4)
    with pytest.raises(argparse.ArgumentTypeError):
        paper_tables.parse_lr_pair("0,1e-4")
    assert paper_tables.lr_tag((2e-4, 5e-4)) == "lr0.0002_0.0005"


def test_only_seeds_picks_from_the_seeds_of_each_model() -> None:
    opts = argparse.Namespace(seeds=3, multi_seed=["scgan"], only_seeds=None)
    assert paper_tables.seeds_to_run("scgan", opts) == [0, 1, 2]
    assert paper_tables.seeds_to_run("gan_no_scene", opts) == [0]
    opts.only_seeds = [2]
    assert paper_tables.seeds_to_run("scgan", opts) == [2]
    assert paper_tables.seeds_to_run("gan_no_scene", opts) == []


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


def _opts(tmp_path: Path, data_root: Path) -> argparse.Namespace:
    return argparse.Namespace(
        n_critic_equivalent=3, data_config=Path("configs/data/synthetic.yaml"), ckpt_every=5, val_every=0,
        accelerator="cpu", batch_size=4, data_root=data_root, num_workers=0, shuffle_buffer=10, in_memory=False,
        eval_batch_size=None, cpu_networks=True, raster=[32, 32, 2.0, 4, 16], gan_betas=None, threads=1,
        work_dir=tmp_path / "work", name="t")


def test_table3_runs_each_ablation_with_its_critic_at_the_cpu_protocol(tmp_path: Path) -> None:
    from benchmarks.common import make_cli
    from benchmarks.paper_report import TABLES

    assert TABLES["table3"][1] == ["constant_velocity", "scgan_1channel", "scgan_mnet", "scgan_no_scene", "scgan"]
    opts = _opts(tmp_path, tmp_path / "data")
    expected = {"scgan_1channel": ("max", True, "dcgan"), "scgan_mnet": ("per_step", True, "mobilenet"),
                "scgan_no_scene": ("per_step", False, "dcgan")}  # (SC-GAN's own: per_step, True, dcgan)
    for config, (occupancy, use_scene, encoder) in expected.items():
        args = paper_tables.run_args(config, opts, tmp_path / config, seed=2, steps=7, lrs=(5e-4, 5e-4))
        hp = make_cli(args, threads=1).model.hparams["model"]["init_args"]
        # the ablation's own critic, the CPU networks and raster of the 2000-step protocol, the seed and budget
        assert (hp["critic_occupancy"], hp["critic_use_scene"], hp["critic_encoder"]) == (occupancy, use_scene, encoder)
        assert (hp["critic_num_blocks"], hp["critic_backbone"], hp["height"], hp["resolution"]) == (4, "mobilenetv3_small_050", 32, 2.0)
        assert args[args.index("--seed_everything") + 1] == "2" and args[args.index("--trainer.max_steps") + 1] == "7"


def test_a_tested_run_records_its_test_scenes(tmp_path: Path) -> None:
    import json

    import yaml

    from benchmarks import paper_report
    from scgan_zoo.metrics import pooled_value
    from tests.conftest import TINY_FIELD, TINY_RASTER

    root, config = tmp_path / "data", tmp_path / "tables.yaml"
    synthetic = dict(
        scenes=4, seed=1, val_scenes=1, test_scenes=2, scenes_per_shard=1, time_stride=20,
        raster_height=TINY_RASTER.height, raster_width=TINY_RASTER.width, raster_resolution=TINY_RASTER.resolution,
        raster_origin=list(TINY_RASTER.origin), field_height=TINY_FIELD.height, field_width=TINY_FIELD.width,
        field_resolution=TINY_FIELD.resolution, field_origin=list(TINY_FIELD.origin), max_neighbors=2,
        oracle_futures=4, oracle_candidates=8,
        world={"num_vehicles": [3, 4], "num_pedestrians": [0, 0], "num_cyclists": [0, 0], "num_steps": 70})
    config.write_text(yaml.safe_dump({"data": {"root": "unused", "synthetic": synthetic}}))
    assert paper_tables.prepare_tables_data(config, root) == {"train": 1, "val": 1, "test": 2}
    assert paper_tables.prepare_tables_data(config, root) == {"train": 1, "val": 1, "test": 2}  # reused
    config.write_text(yaml.safe_dump({"data": {"synthetic": {**synthetic, "scenes": 5, "test_scenes": 3}}}))
    with pytest.raises(SystemExit, match="'test': 2.*asks for .*'test': 3"):
        paper_tables.prepare_tables_data(config, root)
    opts = _opts(tmp_path, root)
    rec = paper_tables.run_one("constant_velocity", opts, tmp_path / "runs" / "constant_velocity.seed0.json", 0, 1, None)
    per_scene = rec["test_per_scene"]
    assert len(per_scene) == 2 and sum(s["actors"] for s in per_scene.values()) == rec["data_counts"]["test"]["samples"]
    for column in ("l2_mean3_avg", "l2_min20_avg", "ord_mean3_avg", "orfp_mean3_avg", "oracle_coverage20",
                   "oracle_precision20"):
        assert pooled_value(per_scene, column) == pytest.approx(rec["metrics"][column], rel=1e-9)
    assert "per_scene" not in rec["metrics"] and "per_scene" not in rec["val_metrics"]
    on_disk = json.loads((tmp_path / "runs" / "constant_velocity.seed0.json").read_text())
    assert paper_report.aggregate([on_disk])["seed_per_scene"] == {0: per_scene}


def test_the_tables_data_config_has_the_protocol_geometry_and_the_larger_test_split() -> None:
    import yaml

    from benchmarks.common import REPO, make_cli
    from scgan_zoo.data.build import SynthDatasetConfig, synthetic_splits

    path = REPO / "benchmarks" / "synthetic_tables.yaml"
    synthetic = yaml.safe_load(path.read_text())["data"]["synthetic"]
    splits = synthetic_splits(SynthDatasetConfig(**synthetic))
    # the committed 2000-step tables' train and val scenes (48 scenes split by the default fractions), 160 test
    old = synthetic_splits(SynthDatasetConfig(scenes=48))
    assert splits["train"] == old["train"] and splits["val"] == old["val"] and len(splits["test"]) == 160
    geometry = [synthetic[k] for k in ("raster_height", "raster_width", "raster_resolution")] + synthetic["raster_origin"]
    assert geometry == [64, 64, 1.0, 10, 32]  # the protocol's --raster 64 64 1.0 10 32
    cli = make_cli(["--config", str(REPO / "configs" / "models" / "scgan.yaml"), "--config", str(path),
                    "--trainer.logger", "false"], threads=1)
    assert cli.datamodule.hparams.synthetic == synthetic
