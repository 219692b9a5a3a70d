"""ByScene: the columns' sums and counts per scene, pooled back to the split's value; pooled_value."""

from __future__ import annotations

import dataclasses
import math

import pytest
import shapely
import torch
from torchmetrics import MetricCollection

from scgan_zoo.batch import Batch
from scgan_zoo.metrics import (
    BatchMetric,
    ByScene,
    WindowMinDisplacementError,
    oracle_metrics,
    paper_metrics,
    pooled_value,
)
from tests.metrics.helpers import FIELD, naive_signed_field, with_oracle

SCENES = ["a", "b", "a", "c", "b", "a"]  # batch 1; batch 2 has scenes b, c (scene b spans both batches)


def _regions() -> tuple[list[bytes], torch.Tensor]:
    """Three lane boxes of growing width and an empty region (skipped by the off-road metrics): WKB and fields."""
    regions = [shapely.box(-5.0, -2.0 - i, 25.0, 2.0 + i) for i in range(3)] + [shapely.Polygon()]
    return [shapely.to_wkb(r) if not r.is_empty else b"" for r in regions], torch.stack([naive_signed_field(r) for r in regions])


def _data() -> list[tuple[torch.Tensor, Batch]]:
    wkb, fields = _regions()
    out = []
    for seed, scenes in ((0, SCENES), (1, ["b", "c", "c"])):
        B, T = len(scenes), 8
        g = torch.Generator().manual_seed(seed)
        future = torch.stack([torch.linspace(2, 16, T), torch.zeros(T)], -1) + 0.5 * torch.randn(B, T, 2, generator=g)
        valid = torch.rand(B, T, generator=g) > 0.1
        pick = [(i + seed) % 4 for i in range(B)]
        batch = Batch.from_dict({
            "future": future, "future_valid": valid, "drivable": [wkb[k] for k in pick], "drivable_dist": fields[pick],
            "meta": [{"drivable_dist_geometry": FIELD.to_dict(), "scene_id": s} for s in scenes],
        })
        preds = future[:, None] + 2.5 * torch.randn(B, 20, T, 2, generator=g)
        out.append((preds, batch))
    return out


def test_pooled_scenes_give_the_collection_value_and_each_scene_its_own() -> None:
    data = _data()
    by, whole = ByScene(paper_metrics()), paper_metrics()
    for preds, batch in data:
        by.update(preds, batch)
        whole.update(preds, batch)
    per_scene, values = by.compute(), whole.compute()
    assert list(per_scene) == ["a", "b", "c"]
    assert [per_scene[s]["actors"] for s in "abc"] == [3, 3, 3]
    assert all(math.isfinite(float(v)) for v in values.values())  # the off-road columns count actors here
    for column, value in values.items():  # every column, the off-road ones included, exactly
        assert pooled_value(per_scene, column) == pytest.approx(float(value), rel=1e-12, abs=1e-12)
    # scene b alone (actors in both batches) against a collection fed only its actors
    alone = paper_metrics()
    for preds, batch in data:
        rows = [i for i, m in enumerate(batch.meta) if m["scene_id"] == "b"]
        alone.update(preds[rows], batch[rows])
    for column, value in alone.compute().items():
        assert pooled_value(per_scene, column, ["b"]) == pytest.approx(float(value), rel=1e-12, abs=1e-12)
    # and l2 mean@3 avg of scene c by hand: per actor the mean over 3 samples of the mean error at its valid points
    errors = [torch.linalg.vector_norm(p[i, :3] - b.future[i], dim=-1)[:, b.future_valid[i]].mean()
              for p, b in data for i, m in enumerate(b.meta) if m["scene_id"] == "c"]
    assert pooled_value(per_scene, "l2_mean3_avg", ["c"]) == pytest.approx(float(torch.stack(errors).mean()), rel=1e-6)
    # a resample counting scene a twice: its sums and counts twice
    rec = per_scene["a"]
    twice = (2 * rec["sums"]["orfp_mean3_avg"] + per_scene["c"]["sums"]["orfp_mean3_avg"]) / (
        2 * rec["counts"]["orfp_mean3_avg"] + per_scene["c"]["counts"]["orfp_mean3_avg"])
    assert pooled_value(per_scene, "orfp_mean3_avg", ["a", "c", "a"]) == pytest.approx(twice)


def test_oracle_columns_only_on_batches_with_the_oracle() -> None:
    (preds, batch), (preds2, batch2) = _data()
    by, whole = ByScene(oracle_metrics(), requires=("oracle_futures", "oracle_weights")), oracle_metrics()
    oracle_batch = with_oracle(preds, batch)
    by.update(preds, oracle_batch)
    whole.update(preds, oracle_batch)
    by.update(preds2, batch2)  # no oracle: skipped (the task skips its oracle metrics there too)
    per_scene = by.compute()
    assert sorted(per_scene) == ["a", "b", "c"] and per_scene["c"]["actors"] == 1
    for column, value in whole.compute().items():
        assert pooled_value(per_scene, column) == pytest.approx(float(value), rel=1e-12)
    with pytest.raises(ValueError, match="oracle_weights"):
        ByScene(oracle_metrics()).update(preds2, batch2)  # without requires: the member's own error


def test_reset_and_clear_errors() -> None:
    (preds, batch), _ = _data()
    by = ByScene(paper_metrics())
    by.update(preds, batch)
    by.reset()
    with pytest.warns(UserWarning, match="before the ``update``"):
        assert by.compute() == {}
    with pytest.raises(TypeError, match="win"):
        ByScene(MetricCollection({"win": BatchMetric(WindowMinDisplacementError("avg"))}))
    with pytest.raises(ValueError, match="not Batch fields"):
        ByScene(paper_metrics(), requires=("oracle",))
    no_scene = dataclasses.replace(batch, meta=[{k: v for k, v in m.items() if k != "scene_id"} for m in batch.meta])
    with pytest.raises(ValueError, match="scene_id"):
        ByScene(paper_metrics()).update(preds, no_scene)
    with pytest.raises(KeyError, match="'z'"):
        pooled_value({"a": {"actors": 1, "sums": {"l2": 1.0}, "counts": {"l2": 1}}}, "l2", ["z"])
    assert math.isnan(pooled_value({"a": {"actors": 1, "sums": {"l2": 0.0}, "counts": {"l2": 0}}}, "l2"))
