"""benchmarks/transfer.py: the folds, the fit's best-checkpoint callback, ORFP by speed class, and the table and
verdict from fake run records (no training here)."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import pytest
import shapely
import torch

from benchmarks import transfer
from scgan_zoo.batch import Batch
from scgan_zoo.geometry import RasterGeometry
from scgan_zoo.metrics import OffRoadFalsePositive
from scgan_zoo.render.distance_field import signed_distance_field
from tests.conftest import random_batch_dict

FIELD = RasterGeometry(height=60, width=40, resolution=1.0, origin=(50, 20))


def test_folds_rotate_every_scenario_through_every_role() -> None:
    folds = transfer.folds(("a", "b", "c"))
    assert folds == [{"train": ["a"], "val": ["b"], "test": ["c"]}, {"train": ["b"], "val": ["c"], "test": ["a"]},
                     {"train": ["c"], "val": ["a"], "test": ["b"]}]
    for role in ("train", "val", "test"):
        assert sorted(f[role][0] for f in folds) == ["a", "b", "c"]
    with pytest.raises(ValueError, match="at least 3 distinct"):
        transfer.folds(("a", "b", "a"))


def test_fold_zero_is_the_hash_split_of_the_sample(av2_sample: Path) -> None:
    from scgan_zoo.data.build import Av2DatasetConfig, av2_splits

    hashed = av2_splits(av2_sample, Av2DatasetConfig(split="hash"))
    assert {k: [Path(p).parent.name[:8] for p in v] for k, v in hashed.items()} == transfer.folds()[0]


def _opts(**kw) -> argparse.Namespace:
    base = dict(seed=0, batch_size=4, steps=6, val_every=2, select_metric="l2_min20_avg", betas=(0.5, 0.9))
    return argparse.Namespace(**{**base, **kw})


def test_fit_args_keep_the_best_validation_checkpoint(tmp_path: Path) -> None:
    """The callbacks given on the command line are merged into the model config's list (whose first one saves
    every 2000 steps): the best-checkpoint callback must still save at each validation."""
    from benchmarks.common import make_cli
    from scgan_zoo.data.build import SynthDatasetConfig, write_synthetic_dataset

    root = tmp_path / "data"
    write_synthetic_dataset(root, SynthDatasetConfig(
        scenes=3, seed=1, scenes_per_shard=1, time_stride=20, oracle_futures=0, **transfer.GEOMETRY,
        world={"num_vehicles": [3, 4], "num_pedestrians": [0, 0], "num_cyclists": [0, 0], "num_steps": 60}))
    args = transfer.fit_args(_opts(), root, tmp_path / "work", 5e-4, None)
    cli = make_cli(args)
    best, last = cli.trainer.checkpoint_callbacks
    assert best.monitor == "val/l2_min20_avg" and best.mode == "min" and best.save_top_k == 1
    assert best._every_n_train_steps == 0 and best._every_n_epochs == 1  # saved at every validation
    assert last.monitor is None and last.save_last and last._every_n_train_steps == 2
    assert cli.trainer.val_check_interval == 6  # 2 generator steps of 3 training batches
    h = cli.model.hparams
    assert h.generator_optimizer["init_args"]["lr"] == 5e-4 and h.critic_optimizer["init_args"]["betas"] == [0.5, 0.9]
    model_args = h.model["init_args"]
    assert model_args["noise_dim"] == 16 and model_args["critic_base_channels"] == 16  # the synthetic checkpoint's
    ft = transfer.fit_args(_opts(), root, tmp_path / "work", 1e-4, transfer.PRETRAINED)
    assert ft[ft.index("--model.init_args.init_from") + 1] == transfer.PRETRAINED
    assert not any(a.startswith(transfer.MODEL_PREFIX) for a in ft)  # the model section is the checkpoint's


def _batch_dict(speeds: list[float]) -> dict:
    """A random batch whose targets have ``speeds`` at t_c and one drivable box each (its exact signed field)."""
    d = random_batch_dict(batch_size=len(speeds), seed=3, field=FIELD)
    d["history"][:, -1, 2] = torch.tensor(speeds)
    box = shapely.box(-5.0, -3.0, 30.0, 3.0)
    d["drivable"] = [shapely.to_wkb(box)] * len(speeds)
    d["drivable_dist"] = torch.from_numpy(signed_distance_field(box, FIELD).astype("float32")).expand(len(speeds), -1, -1).clone()
    return d


def _subset(d: dict, keep: list[bool]) -> dict:
    return {k: ([x for x, m in zip(v, keep) if m] if isinstance(v, list) else v[torch.tensor(keep)]) for k, v in d.items()}


def test_speed_class_orfp_equals_the_metric_on_each_class_alone() -> None:
    speeds = [0.5, 6.0, 1.0, 9.0, 3.0, 0.0]
    d = _batch_dict(speeds)
    batch = Batch.from_dict(d)
    preds = batch.future[:, None] + 3.0 * torch.randn(len(speeds), 4, batch.future.shape[1], 2,
                                                      generator=torch.Generator().manual_seed(0))
    m = transfer.SpeedClassOffRoad(slow=2.0, num_samples=3)
    m.update(preds, batch)
    got = m.compute()
    assert got["slow_targets"] == 3 and got["moving_targets"] == 3
    for key, keep in (("orfp_slow", [s < 2.0 for s in speeds]), ("orfp_moving", [s >= 2.0 for s in speeds])):
        sub = Batch.from_dict(_subset(d, keep))
        ref = OffRoadFalsePositive("avg")
        ref.update_from_batch(preds[torch.tensor(keep), :3], sub)
        assert got[key] == pytest.approx(float(ref.compute()))
        assert 0 < got[key] < 100  # the noise leaves the box sometimes, not always
    whole = OffRoadFalsePositive("avg")
    whole.update_from_batch(preds[:, :3], batch)
    assert int(m.off.sum()) == int(whole.off) and int(m.pairs.sum()) == int(whole.pairs)


# ---------------------------------------------------------------------------------------------- records
def _metrics(ade: float, orfp: float) -> dict:
    return {"l2_mean3_avg": ade + 1, "l2_min3_avg": ade + 0.5, "l2_min20_avg": ade, "ord_mean3_avg": 0.1,
            "orfp_mean3_avg": orfp, "min_ade_6": ade, "min_fde_6": 2 * ade, "miss_rate_6": 0.5,
            "brier_min_fde_6": 2 * ade + 0.3, "orfp_slow": orfp + 1, "orfp_moving": orfp - 1}


def _record(fold: int, name: str, ade: float, orfp: float, val: float | None = None, lr: float | None = None) -> dict:
    return {"fold": fold, "predictor": name, "splits": transfer.folds()[fold], "learning_rate": lr, "fit_seconds": 10.0,
            "metrics": _metrics(ade, orfp), "val_metrics": {"l2_min20_avg": ade if val is None else val},
            "data_counts": {"test": {"scenes": 1, "samples": 100 + fold}}}


def _fold(fold: int, cv: float, ft_val: tuple[float, float], ft_test: tuple[float, float]) -> list[dict]:
    return [_record(fold, "constant_velocity", cv, 5.0), _record(fold, "zoo_scgan_l2", 1.6, 8.0),
            _record(fold, "zoo_scgan", 1.9, 7.0), _record(fold, "scratch", 2.5, 4.0),
            _record(fold, "finetune_lr0.0005", ft_test[0], 4.5, ft_val[0], 5e-4),
            _record(fold, "finetune_lr0.0001", ft_test[1], 6.0, ft_val[1], 1e-4)]


def test_collect_picks_the_finetuning_rate_on_validation_and_averages_complete_folds() -> None:
    records = _fold(0, 2.0, (1.2, 1.1), (1.5, 1.4)) + _fold(1, 1.0, (0.9, 1.3), (1.7, 0.8))
    records += [_record(2, "constant_velocity", 3.0, 5.0)]  # an unfinished fold: in the table, not in the mean
    res = transfer.collect(records, [5e-4, 1e-4], "l2_min20_avg")
    assert res["folds"][0]["rows"]["finetune"]["learning_rate"] == 1e-4  # val 1.1 < 1.2 (test is not looked at)
    assert res["folds"][1]["rows"]["finetune"]["learning_rate"] == 5e-4  # val 0.9 < 1.3, although its test is worse
    assert res["folds"][0]["rows"]["finetune"]["finetune_trials"]["finetune_lr0.0005"]["val_l2_min20_avg"] == 1.2
    assert res["mean_over_folds"] == [0, 1]
    assert res["mean"]["finetune"]["min_ade_6"] == pytest.approx((1.4 + 1.7) / 2)
    assert res["mean"]["constant_velocity"]["orfp_mean3_avg"] == pytest.approx(5.0)
    assert res["mean"]["finetune"]["orfp_mean3_avg"] == pytest.approx((6.0 + 4.5) / 2)

    verdict = transfer.verdict(res, "l2_min20_avg")
    assert set(verdict) == {"fold0", "fold1", "mean"}
    assert verdict["fold0"]["best"] == "finetune" and verdict["fold0"]["beats_cv"] == {
        "min_ade_6": True, "min_fde_6": True, "l2_min20_avg": True, "orfp_mean3_avg_not_higher": False}
    assert verdict["fold1"]["beats_cv"]["min_ade_6"] is False  # 1.7 against constant velocity's 1.0
    assert verdict["fold1"]["finetune_beats_scratch_min_ade_6"] and not verdict["fold1"]["finetune_beats_zoo_min_ade_6"]
    # the best trained row is chosen on validation: scratch where its val is lower, whatever its test says
    res["folds"][1]["rows"]["scratch"]["val_metrics"]["l2_min20_avg"] = 0.5
    assert transfer.verdict(res, "l2_min20_avg")["fold1"]["best"] == "scratch"
    assert res["mean"]["scratch"]["val_l2_min20_avg"] == pytest.approx(2.5)

    res["verdict"] = transfer.verdict(res, "l2_min20_avg")
    text = transfer.table(res)
    assert "- fold1: best trained row on validation `scratch`; against constant velocity: min_ade_6 no" in text
    assert text.count("**Fold ") == 3 and "**Mean over folds [0, 1]**" in text
    lines = [ln for ln in text.splitlines() if ln.startswith("| ")]
    assert len(lines) == 4 + 5 + 5 + 1 + 5  # a header per block; 5 rows in folds 0 and 1, 1 in fold 2, 5 mean rows
    fine = next(ln for ln in lines if ln.startswith("| SC-GAN-l2 fine-tuned") and "(lr 0.0001)" in ln)
    cells = [c.strip() for c in fine.strip("|").split("|")]
    assert cells[3] == "1.400" and cells[5] == "6.00" and cells[8] == "50.0"  # min@20, ORFP, miss rate in %
    assert cells[-1] == "1.100"  # the validation metric that picked it


def test_mean_is_none_where_a_fold_lacks_a_value() -> None:
    assert transfer._mean([1.0, None]) is None and transfer._mean([1.0, 2.0]) == 1.5
    assert math.isclose(transfer._mean([0.1, 0.2, 0.3]), 0.2)


def test_validation_curve_counts_generator_steps(tmp_path: Path) -> None:
    log = tmp_path / "m.csv"
    log.write_text("epoch,step,train/critic_loss,val/l2_min20_avg,val/min_ade_6,val/orfp_mean3_avg\n"
                   "0,29,0.5,,,\n0,59,,1.5,1.6,4.0\n1,119,,1.25,1.3,3.0\n")
    assert transfer.validation_curve(log, "l2_min20_avg") == [
        {"generator_steps": 20, "l2_min20_avg": 1.5, "min_ade_6": 1.6, "orfp_mean3_avg": 4.0},
        {"generator_steps": 40, "l2_min20_avg": 1.25, "min_ade_6": 1.3, "orfp_mean3_avg": 3.0}]


def test_eval_args_name_the_predictor(tmp_path: Path) -> None:
    cv = transfer.eval_args(_opts(), tmp_path, tmp_path / "w", None)
    assert cv[:2] == ["--config", transfer.CV_CONFIG] and "--model.init_args.init_from" not in cv
    gan = transfer.eval_args(_opts(), tmp_path, tmp_path / "w", "x/best.ckpt")
    assert gan[:2] == ["--config", transfer.MODEL_CONFIG] and gan[-2:] == ["--model.init_args.init_from", "x/best.ckpt"]
    assert cv[cv.index("--data.root") + 1] == gan[gan.index("--data.root") + 1] == str(tmp_path)


def test_pretrained_names_the_finetuning_start_and_its_untrained_row() -> None:
    opts = _opts(folds=[1], finetune_lrs=[1e-4], pretrained="scgan.other")
    assert transfer.zoo_predictors(opts.pretrained)["zoo_scgan_l2"] == "scgan.other"
    assert transfer.zoo_predictors()["zoo_scgan_l2"] == transfer.PRETRAINED  # the default, as before
    assert transfer.jobs(opts) == [(1, "constant_velocity"), (1, "zoo_scgan_l2"), (1, "zoo_scgan"), (1, "scratch"),
                                   (1, "finetune_lr0.0001")]
    names = transfer.labels("scgan.other")
    assert "`scgan.other`" in names["finetune"] and "`scgan.other`" in names["zoo_scgan_l2"]
