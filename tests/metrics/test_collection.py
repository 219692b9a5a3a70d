"""paper_metrics: keys, routing of (preds, batch), sample slicing and MetricCollection semantics."""

from __future__ import annotations

from dataclasses import replace

import pytest
import shapely
import torch

from scgan_zoo.batch import Batch
from scgan_zoo.metrics import DisplacementError, OffRoadDistance, OffRoadFalsePositive, paper_metrics
from scgan_zoo.metrics.functional import mean_offroad_distance, offroad_false_positive_rate
from tests.metrics.helpers import FIELD, naive_signed_field

COLUMNS = [
    "l2_mean3_avg", "l2_mean3_final", "ord_mean3_avg", "ord_mean3_final", "orfp_mean3_avg",
    "orfp_mean3_final", "l2_min3_avg", "l2_min3_final", "l2_min20_avg", "l2_min20_final", "spread20_final",
]


def _batch(B: int = 3, T: int = 4, seed: int = 0) -> tuple[torch.Tensor, Batch]:
    g = torch.Generator().manual_seed(seed)
    regions = [shapely.box(-5.0, -2.0 - i, 25.0, 2.0 + i) for i in range(B - 1)] + [shapely.Polygon()]
    future = torch.stack([torch.linspace(2, 16, T), torch.zeros(T)], -1).expand(B, T, 2).clone()
    valid = torch.ones(B, T, dtype=torch.bool)
    valid[0, -1] = False
    preds = future[:, None] + 2.5 * torch.randn(B, 24, T, 2, generator=g)
    batch = Batch.from_dict({
        "future": future,
        "future_valid": valid,
        "drivable": [shapely.to_wkb(r) if not r.is_empty else b"" for r in regions],
        "drivable_dist": torch.stack([naive_signed_field(r) for r in regions]),
        "meta": [{"drivable_dist_geometry": FIELD.to_dict()} for _ in range(B)],
    })
    return preds, batch


def test_columns_match_the_individual_metrics():
    preds, batch = _batch()
    metrics = paper_metrics()
    assert sorted(metrics.keys()) == sorted(COLUMNS)
    metrics.update(preds, batch)
    values = metrics.compute()
    assert sorted(values) == sorted(COLUMNS)
    region_kwargs = {"drivable_wkb": batch.drivable.wkb, "drivable_dist": batch.drivable.dist, "field_geometry": FIELD}
    for point in ("avg", "final"):
        for over, k in (("mean", 3), ("min", 3), ("min", 20)):
            ref = DisplacementError(point, over)
            ref.update(preds[:, :k], batch.future, batch.future_valid)
            assert values[f"l2_{over}{k}_{point}"].item() == pytest.approx(ref.compute().item())
        ord_ = OffRoadDistance(point)
        ord_.update(preds[:, :3], batch.future, batch.future_valid, **region_kwargs)
        assert values[f"ord_mean3_{point}"].item() == pytest.approx(ord_.compute().item())
        orfp = OffRoadFalsePositive(point)
        orfp.update(preds[:, :3], batch.future, batch.future_valid, **region_kwargs)
        assert values[f"orfp_mean3_{point}"].item() == pytest.approx(orfp.compute().item())
    assert values["l2_min20_avg"] <= values["l2_min3_avg"] <= values["l2_mean3_avg"]


def test_collection_semantics():
    preds, batch = _batch()
    metrics = paper_metrics().clone(prefix="val/")
    step = metrics(preds, batch)  # forward: this batch's value, also accumulated
    assert sorted(step) == sorted(f"val/{c}" for c in COLUMNS)
    metrics.update(preds, batch)  # the same batch again: same means
    total = metrics.compute()
    for key in step:
        assert total[key].item() == pytest.approx(step[key].item(), nan_ok=True)
    metrics.reset()
    preds2, batch2 = _batch(seed=1)
    metrics.update(preds2, batch2)
    fresh = paper_metrics()
    fresh.update(preds2, batch2)
    ref = fresh.compute()
    for c in COLUMNS:
        assert metrics.compute()[f"val/{c}"].item() == pytest.approx(ref[c].item())


def test_equal_states_do_not_merge_columns():
    # Predictions on the road: every ORD column is 0 with the same count after the first batch;
    # the columns must still be updated separately on later batches.
    preds, batch = _batch()
    on_road = batch.future[:, None].expand_as(preds).clone()
    metrics = paper_metrics()
    metrics.update(on_road, batch)
    metrics.update(preds, batch)
    values = metrics.compute()
    assert values["ord_mean3_avg"].item() != pytest.approx(values["ord_mean3_final"].item())


def test_clear_errors():
    preds, batch = _batch()
    with pytest.raises(ValueError, match="K >= 20"):
        paper_metrics().update(preds[:, :19], batch)
    with pytest.raises(ValueError, match="target must be"):
        paper_metrics().update(preds[:, :, :3], batch)
    with pytest.raises(ValueError, match="reads Batch.drivable"):
        paper_metrics().update(preds, replace(batch, drivable=None))
    with pytest.raises(TypeError, match="scgan_zoo.batch.Batch"):
        paper_metrics().update(preds, batch.future)


def test_public_functions_equal_the_metric_classes():
    preds, batch = _batch()
    d = batch.drivable
    kw = {"drivable_dist": d.dist, "field_geometry": d.geometry}
    ord_ = OffRoadDistance("final")
    ord_.update(preds, batch.future, batch.future_valid, drivable_wkb=d.wkb, **kw)
    assert mean_offroad_distance(preds, d.wkb, batch.future_valid, point="final", **kw).item() == pytest.approx(
        ord_.compute().item())
    orfp = OffRoadFalsePositive("avg", "exact", tolerance=0.5)
    orfp.update(preds, batch.future, batch.future_valid, drivable_wkb=d.wkb)
    assert offroad_false_positive_rate(
        preds, batch.future, d.wkb, batch.future_valid, path="exact", tolerance=0.5
    ).item() == pytest.approx(orfp.compute().item())


@pytest.mark.parametrize("path", ["fast", "exact"])
def test_statuses_restrict_the_offroad_metrics_to_those_regions(path: str) -> None:
    preds, batch = _batch(B=3)
    statuses = ["nearest_lane", "lane_graph", "empty"]
    batch = Batch.from_dict({**batch.to_dict(), "meta": [{**m, "drivable_status": s}
                                                         for m, s in zip(batch.meta, statuses, strict=True)]})
    for metric in (OffRoadDistance, OffRoadFalsePositive):
        only = metric("avg", path, statuses=("lane_graph",))
        only.update_from_batch(preds, batch)
        ref = metric("avg", path)
        ref.update_from_batch(preds[1:2], batch[1:2])  # the one lane-graph actor alone
        assert only.compute().item() == pytest.approx(ref.compute().item())
        every = metric("avg", path)
        every.update_from_batch(preds, batch)
        assert every.compute().item() != pytest.approx(ref.compute().item())
    with pytest.raises(ValueError, match="statuses must be among"):
        OffRoadDistance(statuses=("lane",))
