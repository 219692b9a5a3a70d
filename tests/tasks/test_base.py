"""`ForecastTask`'s shared evaluation: the note on off-road columns of data without drivable regions."""

from __future__ import annotations

import warnings

import pytest
import shapely
import torch
from lightning.pytorch import Trainer
from torch.utils.data import DataLoader

from scgan_zoo.batch import Batch
from scgan_zoo.tasks import ForecastEvaluation
from tests.conftest import random_batch_dict

NOTE = "no evaluated actor has a drivable region"


def _validate(task: ForecastEvaluation, batches: list[Batch]) -> dict[str, float]:
    trainer = Trainer(accelerator="cpu", devices=1, logger=False, enable_checkpointing=False,
                      enable_progress_bar=False, enable_model_summary=False)
    return trainer.validate(task, dataloaders=DataLoader(batches, batch_size=None), verbose=False)[0]


def _with_regions(batch: dict) -> Batch:
    """Every actor inside a 200 m square (ORD 0): a batch whose off-road columns are defined."""
    batch["drivable"] = [shapely.box(-100, -100, 100, 100).wkb] * len(batch["drivable"])
    batch["drivable_dist"] = -torch.ones_like(batch["drivable_dist"])
    return Batch.from_dict(batch)


def test_nan_offroad_columns_are_explained_once() -> None:
    task = ForecastEvaluation("constant_velocity")
    no_map = [Batch.from_dict(random_batch_dict(batch_size=3))]
    with pytest.warns(UserWarning, match=NOTE):
        metrics = _validate(task, no_map)
    assert metrics["val/ord_mean3_avg"] != metrics["val/ord_mean3_avg"]  # NaN, not 0
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        _validate(task, no_map)
    assert not [w for w in caught if NOTE in str(w.message)]


def test_no_note_when_the_regions_are_there() -> None:
    task = ForecastEvaluation("constant_velocity")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        metrics = _validate(task, [_with_regions(random_batch_dict(batch_size=3))])
    assert metrics["val/ord_mean3_avg"] == pytest.approx(0.0)
    assert not [w for w in caught if NOTE in str(w.message)]


def test_leaderboard_metrics_in_evaluation() -> None:
    task = ForecastEvaluation("constant_velocity", leaderboard=True)
    metrics = _validate(task, [Batch.from_dict(random_batch_dict(batch_size=3, seed=s)) for s in range(2)])
    for k in (1, 6):
        for name in ("min_ade", "min_fde", "miss_rate", "brier_min_fde"):
            assert f"val/{name}_{k}" in metrics, (name, k)
    # identical samples: one mode of probability 1, the same errors as the sample metrics
    assert metrics["val/min_ade_6"] == pytest.approx(metrics["val/l2_min20_avg"], rel=1e-5)
    assert metrics["val/min_fde_1"] == pytest.approx(metrics["val/l2_mean3_final"], rel=1e-5)
    assert metrics["val/brier_min_fde_6"] == pytest.approx(metrics["val/min_fde_6"])
    assert "val/min_ade_6" not in _validate(ForecastEvaluation("constant_velocity"), [
        Batch.from_dict(random_batch_dict(batch_size=3))])
    with pytest.raises(ValueError, match="eval_samples >= 6"):
        ForecastEvaluation("constant_velocity", leaderboard=True, eval_samples=4)
