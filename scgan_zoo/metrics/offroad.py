"""Off-road metrics (ORD, ORFP) as torchmetrics `Metric`s.

Both take the predictions and, per actor, its drivable region: the exact polygon as shapely WKB
(``drivable_wkb``, B items; ``b""`` or an empty geometry = no region) and, for the default
``path="fast"``, the region's signed distance field ``drivable_dist`` [B, Hd, Wd] (metres,
negative inside, +inf for an empty region) on ``field_geometry`` (a `RasterGeometry` or its dict,
shared by the batch; None = `scgan_zoo.schema.default_drivable_field()`), with the fields'
kink cells and boundary segments (``refinement``, a `BoundaryRefinement`; datamodule batches
carry them) that make the lookup exact where interpolation is not::

    metric.update(preds, target, valid, drivable_wkb=..., drivable_dist=..., field_geometry=..., refinement=...)
    metric.update_from_batch(preds, batch)  # the same, read from a `scgan_zoo.batch.Batch`

**Actors whose region is empty are excluded** from both metrics (they add nothing to the sums
or counts). The exact path reads emptiness from the polygon, the fast path from the field (+inf,
as the schema stores an empty region) and decodes a polygon only for its exact fallbacks. See
`scgan_zoo.metrics.functional` for the exact and fast distance paths.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import torch
from torch import Tensor
from torchmetrics import Metric

from scgan_zoo.batch import Batch
from scgan_zoo.geometry import RasterGeometry
from scgan_zoo.metrics.functional._common import Path, Point, _check_choice
from scgan_zoo.metrics.functional.offroad import (
    BoundaryRefinement,
    FieldLookup,
    _offroad_distance_compute,
    _offroad_distance_update,
    _offroad_false_positive_compute,
    _offroad_false_positive_update,
)
from scgan_zoo.metrics.functional.regions import RegionInput
from scgan_zoo.render.drivable import STATUSES


class _OffRoadMetric(Metric):
    full_state_update = False
    is_differentiable = False
    higher_is_better = False

    def __init__(
        self, point: Point = "avg", path: Path = "fast", lookup: FieldLookup | None = None,
        statuses: Sequence[str] | None = None, **kwargs: Any,
    ) -> None:
        super().__init__(**kwargs)
        _check_choice("point", point, ("avg", "final"))
        _check_choice("path", path, ("exact", "fast"))
        if lookup is not None and not isinstance(lookup, FieldLookup):
            raise TypeError(f"lookup must be a FieldLookup or None, got {type(lookup).__name__}")
        unknown = sorted(set(statuses or ()) - set(STATUSES))
        if unknown:
            raise ValueError(f"statuses must be among {STATUSES}, got {unknown}")
        self.point = point
        self.path = path
        self.lookup = lookup
        self.statuses = tuple(statuses) if statuses is not None else None

    def batch_inputs(self, batch: Batch) -> tuple[tuple[Any, ...], dict[str, Any]]:
        """The ``update`` arguments after ``preds`` taken from a `Batch`: ``(args, kwargs)``."""
        by = type(self).__name__
        future, valid, regions = batch.require("future", "future_valid", "drivable", by=by)
        wkb, dist = regions.wkb, regions.dist
        if self.statuses is not None:  # the other actors count as having no region: they are skipped
            if not batch.meta or any("drivable_status" not in m for m in batch.meta):
                raise ValueError(f"{by}(statuses=...) reads Batch.meta['drivable_status'], which these samples lack")
            keep = [m["drivable_status"] in self.statuses for m in batch.meta]
            wkb = [w if k else b"" for w, k in zip(wkb, keep, strict=True)]
            if dist is not None:
                kept = torch.tensor(keep, device=dist.device)[:, None, None]
                dist = torch.where(kept, dist, torch.full_like(dist, math.inf))
        kwargs: dict[str, Any] = {"drivable_wkb": wkb}
        if self.path == "fast":
            if dist is None:
                raise ValueError(f"{by}(path='fast') reads Batch.drivable.dist, which this batch does not have")
            kwargs["drivable_dist"] = dist
            kwargs["field_geometry"] = regions.geometry
            kwargs["refinement"] = regions.refinement
        return (future, valid), kwargs

    def update_from_batch(self, preds: Tensor, batch: Batch) -> None:
        """``update(preds, future, future_valid, drivable_wkb=..., drivable_dist=..., ...)`` from the batch."""
        args, kwargs = self.batch_inputs(batch)
        self.update(preds, *args, **kwargs)


class OffRoadDistance(_OffRoadMetric):
    """ORD: mean distance (metres) from the predicted points to the actor's drivable region, 0 inside.

    Per actor: the mean over the K samples and over the valid timesteps (``point="avg"``) or the
    final point ``T - 1`` (``"final"``, actors with an invalid final ground-truth point skipped);
    the dataset value is the mean over actors with a non-empty region (sum/count states).
    ``target`` is only shape-checked (ORD does not depend on it); ``valid`` selects the same
    timesteps the displacement errors use.

    Args:
        point: ``"avg"`` or ``"final"``.
        path: ``"fast"`` (distance-field lookup, default) or ``"exact"`` (shapely, the reference).
        lookup: when the fast path trusts the field (`scgan_zoo.metrics.functional.FieldLookup`;
            None = its defaults).
        statuses: count only actors whose ``meta["drivable_status"]`` is one of these (e.g.
            ``("lane_graph",)``: regions found on the lane graph, no fallback); None = every actor with a region.
    """

    total: Tensor
    count: Tensor

    def __init__(
        self, point: Point = "avg", path: Path = "fast", lookup: FieldLookup | None = None,
        statuses: Sequence[str] | None = None, **kwargs: Any,
    ) -> None:
        super().__init__(point, path, lookup, statuses, **kwargs)
        self.add_state("total", default=torch.tensor(0.0, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("count", default=torch.tensor(0, dtype=torch.int64), dist_reduce_fx="sum")

    def update(
        self,
        preds: Tensor,
        target: Tensor | None = None,
        valid: Tensor | None = None,
        *,
        drivable_wkb: RegionInput,
        drivable_dist: Tensor | None = None,
        field_geometry: RasterGeometry | Mapping[str, Any] | None = None,
        refinement: BoundaryRefinement | None = None,
    ) -> None:
        if target is not None and (target.ndim != 3 or tuple(target.shape) != (preds.shape[0], *preds.shape[2:])):
            raise ValueError(f"target must be [B, T, 2] to match preds {tuple(preds.shape)}, got {tuple(target.shape)}")
        total, count = _offroad_distance_update(
            preds, valid, drivable_wkb, drivable_dist, field_geometry, self.point, self.path, self.lookup, refinement
        )
        self.total += total.to(self.total)
        self.count += count.to(self.count)

    def compute(self) -> Tensor:
        return _offroad_distance_compute(self.total, self.count)

    def sum_count(self) -> tuple[Tensor, Tensor]:
        """``(total, count)``: ``compute() == sum / count`` (`scgan_zoo.metrics.base.SumCountMetric.sum_count`)."""
        return self.total, self.count


class OffRoadFalsePositive(_OffRoadMetric):
    """ORFP (%): share of predicted points off the drivable region where the ground truth is on it.

    Counted over the (actor, sample, timestep) pairs with a valid ground-truth point within
    ``tolerance`` of a non-empty region (``point="avg"``: all valid timesteps; ``"final"``: the
    final point only); a pair is off-road when the predicted point is farther than ``tolerance``.
    The value is ``100 * off / pairs`` over the dataset (both are sum states).

    Args:
        point: ``"avg"`` or ``"final"``.
        path: ``"fast"`` (default) or ``"exact"``.
        tolerance: metres; distances up to this count as on-road (default 0).
        lookup, statuses: as for `OffRoadDistance`.
    """

    off: Tensor
    pairs: Tensor

    def __init__(
        self,
        point: Point = "avg",
        path: Path = "fast",
        tolerance: float = 0.0,
        lookup: FieldLookup | None = None,
        statuses: Sequence[str] | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(point, path, lookup, statuses, **kwargs)
        if not tolerance >= 0:
            raise ValueError(f"tolerance must be >= 0 metres, got {tolerance}")
        self.tolerance = float(tolerance)
        self.add_state("off", default=torch.tensor(0, dtype=torch.int64), dist_reduce_fx="sum")
        self.add_state("pairs", default=torch.tensor(0, dtype=torch.int64), dist_reduce_fx="sum")

    def update(
        self,
        preds: Tensor,
        target: Tensor,
        valid: Tensor | None = None,
        *,
        drivable_wkb: RegionInput,
        drivable_dist: Tensor | None = None,
        field_geometry: RasterGeometry | Mapping[str, Any] | None = None,
        refinement: BoundaryRefinement | None = None,
    ) -> None:
        off, pairs = _offroad_false_positive_update(
            preds, target, valid, drivable_wkb, drivable_dist, field_geometry,
            self.point, self.path, self.tolerance, self.lookup, refinement,
        )
        self.off += off.to(self.off)
        self.pairs += pairs.to(self.pairs)

    def compute(self) -> Tensor:
        return _offroad_false_positive_compute(self.off, self.pairs)

    def sum_count(self) -> tuple[Tensor, Tensor]:
        """``(100 * off, pairs)``: ``compute() == sum / count`` (`scgan_zoo.metrics.base.SumCountMetric.sum_count`)."""
        return _offroad_false_positive_compute(self.off, torch.ones_like(self.pairs)), self.pairs
