"""Functional trajectory metrics: the math behind `scgan_zoo.metrics` (torchmetrics style).

Each metric has an ``_update`` function that turns one batch into additive statistics
(``sum``, ``count``) and a ``_compute`` function that turns the accumulated statistics into the
value; the classes in `displacement` and `offroad` only keep those statistics as states with
``dist_reduce_fx="sum"``, so the distributed value equals the single-process one.

Shapes: ``B`` actors, ``K`` predicted samples per actor, ``T`` future points.

* ``preds``  [B, K, T, 2] predicted positions (actor frame, metres)
* ``target`` [B, T, 2] ground-truth positions
* ``valid``  [B, T] bool, whether the ground-truth point is observed (``None``: all observed)

Reductions (the same for every metric): a per-actor value is computed over the actor's valid
timesteps (``"avg"``) or its final point ``T - 1`` (``"final"``; actors whose final ground-truth
point is invalid are excluded), reduced over the K samples, then averaged over the actors that
have at least one evaluated point. ORFP is a pooled ratio over (actor, sample, timestep) pairs.

Off-road distances
------------------
The drivable region of each actor is a shapely polygon in its actor frame (WKB bytes, ``b""``
or an empty geometry for "no region"; actors with an empty region are excluded from the off-road
metrics). Two ways to get the distance from a point to the region (0 inside):

* ``"exact"``: `shapely.distance` to the polygon (vectorised, CPU, float64). The reference.
* ``"fast"``: bilinear interpolation of the region's signed distance field (metres, negative
  inside, on a `RasterGeometry`) with torch on the points' device, clamped at 0. Interpolating a
  distance field is exact where it is locally a unit-slope plane (near a straight boundary) but
  sags by up to ~0.4 of a cell on ridges and at polygon corners. In those *kink cells* (found when
  the dataset is built, `scgan_zoo.render.distance_field`) the points get the exact distance to the
  cell's candidate boundary segments instead (`BoundaryRefinement`, `segment_distance`), also in
  torch on the device; without that data a run-time kink test sends them to the exact path. Points
  outside the field's pixel-centre grid, lookups beyond ``FieldLookup.exact_beyond`` and non-finite
  lookups are recomputed exactly (shapely), point by point.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import shapely
import torch
import torch.nn.functional as F
from torch import Tensor

from scgan_zoo.geometry import RasterGeometry
from scgan_zoo.schema import SEGMENT_COLUMNS, default_drivable_field

Point = Literal["avg", "final"]
OverSamples = Literal["mean", "min"]
Path = Literal["exact", "fast"]

_POLYGONAL = {shapely.GeometryType.POLYGON, shapely.GeometryType.MULTIPOLYGON}


@dataclass(frozen=True)
class FieldLookup:
    """When the fast path trusts its distance-field lookup (else it computes the point exactly).

    Args:
        kink_tol: metres, for batches without a `BoundaryRefinement` (with one, the kink cells were
            chosen when the dataset was built). Bilinear interpolation reproduces a distance field
            exactly where it is a unit-slope plane (near straight boundaries) but sags by up to ~0.4
            of a cell on ridges and at polygon corners: points in cells whose four corner values
            are not such a plane within ``kink_tol`` are recomputed exactly (the test of
            `scgan_zoo.render.distance_field.kink_cells`, cell by cell). None disables the check.
        exact_beyond: metres; lookups above this are recomputed exactly, for fields that are only
            accurate near the boundary. None (the default) trusts the field everywhere: the
            project's fields (`scgan_zoo.render.distance_field.signed_distance_field`) are exact at the
            cell centres up to float16 rounding (<= 0.031 m at 64-128 m from the boundary).
    """

    kink_tol: float | None = 0.05
    exact_beyond: float | None = None

    def __post_init__(self) -> None:
        for name in ("kink_tol", "exact_beyond"):
            v = getattr(self, name)
            if v is not None and not v > 0:
                raise ValueError(f"FieldLookup.{name} must be > 0 metres or None, got {v}")


_DEFAULT_LOOKUP = FieldLookup()
_BYTES = (bytes, bytearray, memoryview)
_RING_OFFSETS = torch.tensor([-1, 0, 1])  # a stored boundary segment's row and its ring neighbours'


@functools.lru_cache(maxsize=256)
def _scalar(value: float) -> Tensor:
    """A cached 0-dim CPU tensor (usable with tensors on any device; saves creating one per call)."""
    return torch.tensor(value)


# ---------------------------------------------------------------------------------- input checks
def _check_choice(name: str, value: str, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ValueError(f"{name} must be one of {choices}, got {value!r}")


def _check_trajectories(preds: Tensor, target: Tensor | None, valid: Tensor | None) -> Tensor:
    """Validate shapes; return the boolean mask [B, T] (all True when ``valid`` is None)."""
    if not isinstance(preds, Tensor) or preds.ndim != 4 or preds.shape[-1] != 2:
        shape = tuple(preds.shape) if isinstance(preds, Tensor) else type(preds).__name__
        raise ValueError(f"preds must be a tensor [B, K, T, 2], got {shape}")
    B, K, T, _ = preds.shape
    if K < 1 or T < 1:
        raise ValueError(f"preds must have at least one sample and one timestep, got {tuple(preds.shape)}")
    if not bool(torch.isfinite(preds).all()):
        raise ValueError("preds contains NaN or infinite values")
    if target is not None and (not isinstance(target, Tensor) or tuple(target.shape) != (B, T, 2)):
        shape = tuple(target.shape) if isinstance(target, Tensor) else type(target).__name__
        raise ValueError(f"target must be [B, T, 2] = {(B, T, 2)} to match preds {tuple(preds.shape)}, got {shape}")
    if valid is None:
        return torch.ones(B, T, dtype=torch.bool, device=preds.device)
    if not isinstance(valid, Tensor) or tuple(valid.shape) != (B, T):
        shape = tuple(valid.shape) if isinstance(valid, Tensor) else type(valid).__name__
        raise ValueError(f"valid must be [B, T] = {(B, T)} to match preds {tuple(preds.shape)}, got {shape}")
    return valid.to(device=preds.device, dtype=torch.bool)


def _batch_key(batch: Mapping[str, Any], key: str) -> Any:
    try:
        return batch[key]
    except KeyError:
        raise KeyError(f"batch has no {key!r} entry (keys: {sorted(batch)})") from None


def _point_mask(valid: Tensor, point: Point) -> Tensor:
    """The evaluated timesteps [B, T]: all valid ones ("avg") or only a valid final point ("final")."""
    if point == "avg":
        return valid
    mask = torch.zeros_like(valid)
    mask[:, -1] = valid[:, -1]
    return mask


def _mean_compute(total: Tensor, count: Tensor) -> Tensor:
    """``total / count`` as float; NaN when nothing was counted."""
    return total.double() / count.double()


# ---------------------------------------------------------------------------------- displacement
def displacement_errors(preds: Tensor, target: Tensor) -> Tensor:
    """L2 distances [B, K, T] between each predicted point and the ground truth at that time."""
    return torch.linalg.vector_norm(preds - target[:, None], dim=-1)


def _displacement_update(
    preds: Tensor,
    target: Tensor,
    valid: Tensor | None = None,
    point: Point = "avg",
    over_samples: OverSamples = "mean",
) -> tuple[Tensor, Tensor]:
    """Sum over actors of the per-actor displacement error, and the number of actors counted.

    Per actor and sample: mean L2 error over the evaluated timesteps (ADE) or the final-point
    error (FDE); then mean or min over the K samples. Actors without an evaluated point are skipped.
    Returns ``(sum [] float64, count [] int64)``.
    """
    _check_choice("point", point, ("avg", "final"))
    _check_choice("over_samples", over_samples, ("mean", "min"))
    mask = _point_mask(_check_trajectories(preds, target, valid), point)  # [B, T]
    err = displacement_errors(preds.double(), target.double())  # [B, K, T]
    n = mask.sum(-1)  # [B]
    # where(), not a product: unobserved ground truth may hold NaN
    per_sample = torch.where(mask[:, None], err, 0.0).sum(-1) / n.clamp(min=1)[:, None]  # [B, K]
    per_actor = per_sample.mean(-1) if over_samples == "mean" else per_sample.amin(-1)
    counted = n > 0
    return per_actor[counted].sum(), counted.sum()


def _displacement_compute(total: Tensor, count: Tensor) -> Tensor:
    return _mean_compute(total, count)


def displacement_error(
    preds: Tensor,
    target: Tensor,
    valid: Tensor | None = None,
    point: Point = "avg",
    over_samples: OverSamples = "mean",
) -> Tensor:
    """ADE (``point="avg"``) or FDE (``"final"``) over a batch, mean@K or min@K (see `DisplacementError`)."""
    return _displacement_compute(*_displacement_update(preds, target, valid, point, over_samples))


# ---------------------------------------------------------------------------------- regions
RegionInput = Sequence[bytes | shapely.Geometry | None] | np.ndarray


def _decode_one(g: bytes | shapely.Geometry | None, i: int) -> shapely.Geometry:
    if g is None or (isinstance(g, (bytes, bytearray, memoryview)) and len(g) == 0):
        return shapely.Polygon()
    if isinstance(g, (bytes, bytearray, memoryview)):
        try:
            return shapely.from_wkb(bytes(g))
        except shapely.errors.GEOSException as e:
            raise ValueError(f"drivable_wkb[{i}]: not a valid WKB geometry: {e}") from e
    if not isinstance(g, shapely.Geometry):
        raise ValueError(f"drivable_wkb[{i}]: expected WKB bytes or a shapely geometry, got {type(g).__name__}")
    return g


def _check_regions(drivable_wkb: RegionInput, batch_size: int) -> None:
    if isinstance(drivable_wkb, (bytes, str)) or len(drivable_wkb) != batch_size:
        got = "a single bytes object" if isinstance(drivable_wkb, (bytes, str)) else f"{len(drivable_wkb)} items"
        raise ValueError(f"drivable_wkb must hold one region per actor ({batch_size}), got {got}")


def decode_regions(drivable_wkb: RegionInput, batch_size: int, which: Sequence[int] | None = None) -> np.ndarray:
    """Decode drivable regions (WKB bytes, shapely geometries, ``b""``/None = empty) -> object array [B].

    Empty regions become empty polygons; non-polygonal ones raise. With ``which``, only those
    indices are decoded (the others stay None).
    """
    _check_regions(drivable_wkb, batch_size)
    out = np.empty(batch_size, dtype=object)
    idx = list(range(batch_size)) if which is None else list(which)
    wkb = [i for i in idx if isinstance(drivable_wkb[i], (bytes, bytearray, memoryview)) and len(drivable_wkb[i])]
    if wkb:  # one vectorised call; on failure, decode one by one to name the bad item
        try:
            out[wkb] = shapely.from_wkb(np.array([bytes(drivable_wkb[i]) for i in wkb], dtype=object))
        except shapely.errors.GEOSException:
            for i in wkb:
                _decode_one(drivable_wkb[i], i)
            raise
    for i in set(idx) - set(wkb):
        out[i] = _decode_one(drivable_wkb[i], i)
    sel = out[idx]
    bad = ~shapely.is_empty(sel) & ~np.isin(shapely.get_type_id(sel), [int(t) for t in _POLYGONAL])
    if bad.any():
        i = idx[int(np.flatnonzero(bad)[0])]
        raise ValueError(f"drivable_wkb[{i}]: the drivable region must be a (Multi)Polygon, got {out[i].geom_type}")
    return out


def _as_geometry(field_geometry: RasterGeometry | Mapping[str, Any] | None) -> RasterGeometry:
    if field_geometry is None:
        return default_drivable_field()
    if isinstance(field_geometry, RasterGeometry):
        return field_geometry
    return RasterGeometry.from_dict(field_geometry)


def exact_offroad_distance(points: Tensor, drivable_wkb: RegionInput) -> tuple[Tensor, Tensor]:
    """Exact distance [B, P] from points [B, P, 2] (actor frame) to each actor's region, 0 inside.

    Vectorised `shapely.distance` in float64 on the CPU, returned on the points' device and dtype;
    NaN for empty regions and non-finite points. Also returns the non-empty mask [B].
    """
    B, P, _ = points.shape
    regions = decode_regions(drivable_wkb, B)
    xy = points.detach().to("cpu", torch.float64).numpy().reshape(B * P, 2)
    finite = np.isfinite(xy).all(-1)  # non-finite points (e.g. unobserved ground truth) -> NaN
    dist = np.full(B * P, np.nan)
    dist[finite] = shapely.distance(np.repeat(regions, P)[finite], shapely.points(xy[finite]))
    nonempty = torch.from_numpy(~shapely.is_empty(regions)).to(points.device)
    return torch.from_numpy(dist.reshape(B, P)).to(device=points.device, dtype=points.dtype), nonempty


@dataclass(frozen=True)
class BoundaryRefinement:
    """The kink cells of a batch's distance fields and their boundary segments.

    Built by `scgan_zoo.render.distance_field.drivable_field`, stored per sample and collated by
    the datamodule (see `scgan_zoo.schema`); `from_batch` reads them from a batch.

    Args:
        kink_index: int [B, Hd, Wd]: at the top-left centre ``(row, col)`` of each kink cell, its row
            (>= 1) in ``kink_segments``; 0 elsewhere.
        kink_segments: int [B, 1 + N, 4] rows of ``segments`` nearest to each kink cell's corners
            (row 0 is not used); with the rows before and after them (their ring neighbours, see
            `scgan_zoo.render.distance_field.DrivableField`) they are the cell's candidates.
        segments: float [B, S, 9] with the columns `scgan_zoo.schema.SEGMENT_COLUMNS`: oriented
            boundary segments from ``a`` to ``a + d`` (region on the left), ``1 / |d|^2`` and the vertex
            pseudo-normals at both ends, actor-frame metres.
    """

    kink_index: Tensor
    kink_segments: Tensor
    segments: Tensor

    KEYS = ("drivable_kink_index", "drivable_kink_segments", "drivable_segments")

    @classmethod
    def from_batch(cls, batch: Mapping[str, Any]) -> BoundaryRefinement | None:
        """The refinement of a datamodule batch; None when the batch carries none."""
        present = [k in batch for k in cls.KEYS]
        if not any(present):
            return None
        if not all(present):
            missing = [k for k, p in zip(cls.KEYS, present, strict=True) if not p]
            raise KeyError(f"batch has only part of the boundary refinement: {missing} missing")
        return cls(*(batch[k] for k in cls.KEYS))

    def check(self, batch_size: int, height: int, width: int) -> None:
        """Shape checks against the batch size and field size, naming the bad field."""
        ki, ks, sg = self.kink_index, self.kink_segments, self.segments
        if tuple(ki.shape) != (batch_size, height, width):
            raise ValueError(f"drivable_kink_index must be [B, Hd, Wd] = {(batch_size, height, width)}, got {tuple(ki.shape)}")
        if ks.ndim != 3 or ks.shape[0] != batch_size or ks.shape[1] < 2 or ks.shape[2] < 1:
            raise ValueError(f"drivable_kink_segments must be [B, 1 + N, C], N, C >= 1, B = {batch_size}, got {tuple(ks.shape)}")
        ncol = len(SEGMENT_COLUMNS)
        if sg.ndim != 3 or sg.shape[0] != batch_size or sg.shape[1] < 1 or sg.shape[2] != ncol:
            raise ValueError(f"drivable_segments must be [B, S >= 1, {ncol}] with B = {batch_size}, got {tuple(sg.shape)}")


def segment_distance(q: Tensor, segments: Tensor) -> Tensor:
    """Distance [M] from points ``q`` [M, 2] to the region outlined by their candidate segments, 0 inside.

    ``segments`` [M, C, 9] as in `BoundaryRefinement`. The nearest candidate gives the distance, the
    side of it inside/outside: ``v`` (from the nearest point ``p = a + t d`` to ``q``) against the
    pseudo-normal at an end (t = 0 or 1); for an interior ``p``, ``v`` is along the edge normal, with
    which both end pseudo-normals have a positive dot product, so ``v . lerp(na, nb, t)`` has the right
    sign for every ``t``. Exact when the candidates hold a nearest boundary segment of each point.
    (Few, fused ops on contiguous operands: at these sizes an op's overhead exceeds its arithmetic.)
    """
    ax, ay, dx, dy, inv_len2, nax, nay, nbx, nby = segments.unbind(-1)  # [M, C] (strided views)
    vx, vy = q[:, 0:1] - ax, q[:, 1:2] - ay
    t = torch.addcmul(vx * dx, vy, dy).mul_(inv_len2).clamp_(0.0, 1.0)
    vx = torch.addcmul(vx, t, dx, value=-1)  # q minus its nearest point on each candidate
    vy = torch.addcmul(vy, t, dy, value=-1)
    side = torch.addcmul(torch.lerp(nax, nbx, t) * vx, torch.lerp(nay, nby, t), vy)  # > 0 outside
    dist, k = torch.hypot(vx, vy).min(-1, keepdim=True)
    return torch.where(side.gather(1, k) > 0, dist, 0.0)[:, 0]


def _in_inference_mode(fn: Any) -> Any:
    """Run ``fn`` under `torch.inference_mode` (no autograd or version-counter bookkeeping: per-op
    overhead dominates the fast path) and clone its tensors out of it, so callers may modify them."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> tuple[Tensor, ...]:
        with torch.inference_mode():
            out = fn(*args, **kwargs)
        return tuple(t.clone() for t in out)

    return wrapper


@_in_inference_mode
def fast_offroad_distance(
    points: Tensor,
    drivable_dist: Tensor,
    field_geometry: RasterGeometry | Mapping[str, Any] | None = None,
    drivable_wkb: RegionInput | None = None,
    lookup: FieldLookup | None = None,
    return_fallback: bool = False,
    refinement: BoundaryRefinement | None = None,
) -> tuple[Tensor, Tensor] | tuple[Tensor, Tensor, Tensor]:
    """Distance [B, P] from points [B, P, 2] to each region by bilinear lookup in its signed field.

    Args:
        points: actor-frame metres [B, P, 2].
        drivable_dist: signed distance fields [B, Hd, Wd] (metres, negative inside, +inf everywhere
            for an empty region) on ``field_geometry``, on any device (the points' device is used).
        field_geometry: the fields' `RasterGeometry` (or its dict); None = `default_drivable_field()`.
        drivable_wkb: the exact regions (`decode_regions` input), decoded only for the actors that
            have points needing the exact fallback; required only when there are such points.
        lookup: when the lookup is trusted (`FieldLookup`; None = its defaults).
        return_fallback: also return the bool mask [B, P] of points computed exactly with shapely.
        refinement: the fields' kink cells and boundary segments (`BoundaryRefinement`). With it,
            points in kink cells get the exact point-segment distance to their cell's candidate
            segments (on the points' device) and ``lookup.kink_tol`` is not used; without it, the
            runtime kink test of ``lookup`` sends those points to the exact fallback.

    Returns ``(dist [B, P], nonempty [B])`` (+ ``fallback``). A region is empty when its field is
    +inf, its WKB is ``b""``/None or a decoded fallback polygon is empty (no decoding just for
    that); entries of empty regions and non-finite points are NaN. Points are mapped with
    `RasterGeometry.to_row_col` (integer = pixel centre); points outside the pixel-centre grid (row
    in [0, Hd - 1], col in [0, Wd - 1]), untrusted lookups (see `FieldLookup`) and non-finite
    lookups use the exact distance, point by point.
    """
    geometry = _as_geometry(field_geometry)
    B, P, _ = points.shape
    H, W = geometry.height, geometry.width
    if H < 2 or W < 2:
        raise ValueError(f"fast_offroad_distance: the distance field must be at least 2x2 pixels, got {H}x{W}")
    if drivable_dist.ndim != 3 or tuple(drivable_dist.shape) != (B, H, W):
        raise ValueError(
            f"drivable_dist must be [B, Hd, Wd] = {(B, H, W)} (batch size x field geometry {geometry}), "
            f"got {tuple(drivable_dist.shape)}"
        )
    if drivable_wkb is not None:
        _check_regions(drivable_wkb, B)
    if refinement is not None:
        refinement.check(B, H, W)
    lookup = lookup if lookup is not None else _DEFAULT_LOOKUP
    device = points.device
    field = drivable_dist.to(device=device, dtype=torch.float32).reshape(B, H * W)
    nonempty = field[:, 0] < math.inf  # a non-empty region has a finite distance everywhere
    if drivable_wkb is not None:  # b"" / None are empty without decoding anything
        if None in drivable_wkb or b"" in drivable_wkb:  # (a quick test first: this runs per batch)
            blank = [i for i, g in enumerate(drivable_wkb) if g is None or (isinstance(g, _BYTES) and not len(g))]
            nonempty[blank] = False

    # Per-op overhead dominates at these sizes, so the lookup below is written in few, fused ops.
    pts = points.float()  # (no autograd under inference_mode: no detach needed)
    x, y = pts[..., 0], pts[..., 1]
    # grid_sample coordinates (x = column, y = row) of the pixel-centre grid: -1 and 1 are the outer
    # centres (align_corners); `RasterGeometry.to_row_col` composed with that normalisation.
    row_a, col_a = geometry.to_row_col(0.0, 0.0)
    sx, sy = 2 / (W - 1), 2 / (H - 1)
    grid = pts.new_empty(B, P, 2)
    gx, gy = grid[..., 0], grid[..., 1]
    torch.add(_scalar(col_a * sx - 1), y, alpha=-sx / geometry.resolution, out=gx)
    torch.add(_scalar(row_a * sy - 1), x, alpha=-sy / geometry.resolution, out=gy)
    trusted = torch.maximum(gx.abs(), gy.abs()) <= 1  # inside the grid; False for NaN/inf points
    grid = grid.nan_to_num_(nan=0.0)  # non-finite points are looked up somewhere, then set NaN below
    value = F.grid_sample(
        field.view(B, 1, H, W), grid[:, None], mode="bilinear", padding_mode="border", align_corners=True
    ).view(B, P)
    if lookup.exact_beyond is not None:
        trusted &= value <= lookup.exact_beyond
    dist = value.clamp(min=0).to(points.dtype)
    # The cell (top-left centre) of each point, from the finite grid coordinates.
    r0 = torch.add(_scalar((H - 1) / 2), gy, alpha=(H - 1) / 2).floor_().clamp_(0, H - 2)
    c0 = torch.add(_scalar((W - 1) / 2), gx, alpha=(W - 1) / 2).floor_().clamp_(0, W - 2)
    idx = torch.add(c0, r0, alpha=W).long()  # flat index row * W + col

    if refinement is not None:
        # Kink cells: the exact distance to the cell's candidate segments instead of the lookup.
        # Untrusted points (outside the grid, on a clamped edge cell; non-finite) are refined too but
        # then replaced by the exact fallback: cheaper than masking them out here.
        kink_row = refinement.kink_index.to(device).reshape(B, H * W).gather(1, idx)  # 0 = no kink cell
        flat = kink_row.view(-1).nonzero().squeeze(1)  # [M] flat (actor, point) indices
        if len(flat):
            N, C = refinement.kink_segments.shape[1:]
            S = refinement.segments.shape[1]
            b = flat // P
            cell_rows = torch.add(kink_row.take(flat), b, alpha=N)
            nearest = refinement.kink_segments.to(device).reshape(B * N, C).index_select(0, cell_rows)
            marked = nearest[:, 0] < 0  # cells the build left to the exact path
            if bool(marked.any()):
                trusted.view(-1)[flat[marked]] = False
                flat, b, nearest = flat[~marked], b[~marked], nearest[~marked]
        if len(flat):
            # rows of the flattened table: each stored one with the rows around it (its ring neighbours)
            rows = (torch.add(nearest, b[:, None], alpha=S)[..., None] + _RING_OFFSETS.to(device)).view(-1)
            C = 3 * C
            segs = refinement.segments.to(device=device, dtype=torch.float32).reshape(B * S, -1).index_select(0, rows)
            q = pts.reshape(B * P, 2).index_select(0, flat)
            dist.view(-1).index_copy_(0, flat, segment_distance(q, segs.view(len(flat), C, -1)).to(points.dtype))
    elif lookup.kink_tol is not None:
        res = geometry.resolution
        f00 = field.gather(1, idx)
        f01 = field.gather(1, idx + 1)
        f10 = field.gather(1, idx + W)
        f11 = field.gather(1, idx + (W + 1))
        d_r = (f10 - f00) + (f11 - f01)
        d_c = (f01 - f00) + (f11 - f10)
        twist = (f00 - f01 - f10 + f11).abs()
        grad2 = (d_r.square() + d_c.square()) / (2 * res) ** 2
        # sqrt(1 - grad2) * res / 2 <= kink_tol, squared (as `kink_cells` writes it):
        planar = (twist <= lookup.kink_tol) & (grad2 >= 1 - (2 * lookup.kink_tol / res) ** 2)
        deep = torch.maximum(torch.maximum(f00, f01), torch.maximum(f10, f11)) < -math.sqrt(0.5) * res
        trusted &= planar | deep

    if not bool(nonempty.all()):
        dist.masked_fill_(~nonempty[:, None], math.nan)
    fallback = ~trusted if not bool(trusted.all()) else None
    if fallback is not None:
        finite = torch.isfinite(x) & torch.isfinite(y)
        dist.masked_fill_(~finite, math.nan)
        fallback &= finite & nonempty[:, None]
    if fallback is not None and int(torch.count_nonzero(fallback)):
        if drivable_wkb is None:
            raise ValueError(
                f"fast_offroad_distance: {int(fallback.sum())} points lie outside the distance field or on "
                "unreliable cells and need the exact regions: pass drivable_wkb"
            )
        b_idx = fallback.nonzero()[:, 0].cpu().numpy()
        needed = np.unique(b_idx)
        regions = decode_regions(drivable_wkb, B, which=needed.tolist())
        xy = points[fallback].detach().to("cpu", torch.float64).numpy()
        exact = shapely.distance(regions[b_idx], shapely.points(xy))
        dist[fallback] = torch.from_numpy(exact).to(device=device, dtype=points.dtype)
        empty = needed[shapely.is_empty(regions[needed])]  # the polygon has the last word
        if len(empty):
            nonempty[torch.from_numpy(empty).to(device)] = False
            dist[nonempty.logical_not()] = math.nan
    if not return_fallback:
        return dist, nonempty
    return dist, nonempty, (fallback if fallback is not None else torch.zeros_like(trusted))


def offroad_distance(
    points: Tensor,
    drivable_wkb: RegionInput,
    drivable_dist: Tensor | None = None,
    field_geometry: RasterGeometry | Mapping[str, Any] | None = None,
    path: Path = "fast",
    lookup: FieldLookup | None = None,
    refinement: BoundaryRefinement | None = None,
) -> tuple[Tensor, Tensor]:
    """Distances [B, P] from points [B, P, 2] to each actor's drivable region, and the non-empty mask [B].

    ``path="fast"`` needs ``drivable_dist`` and uses ``refinement`` when given (see
    `fast_offroad_distance`); ``"exact"`` ignores both. Entries of empty regions are NaN.
    """
    _check_choice("path", path, ("exact", "fast"))
    if points.ndim != 3 or points.shape[-1] != 2:
        raise ValueError(f"points must be [B, P, 2], got {tuple(points.shape)}")
    if path == "exact":
        return exact_offroad_distance(points, drivable_wkb)
    if drivable_dist is None:
        raise ValueError('offroad_distance: path="fast" needs drivable_dist [B, Hd, Wd] (or use path="exact")')
    return fast_offroad_distance(points, drivable_dist, field_geometry, drivable_wkb, lookup, refinement=refinement)


def _pred_and_target_distances(
    preds: Tensor,
    target: Tensor | None,
    drivable_wkb: RegionInput,
    drivable_dist: Tensor | None,
    field_geometry: RasterGeometry | Mapping[str, Any] | None,
    path: Path,
    lookup: FieldLookup | None,
    refinement: BoundaryRefinement | None,
) -> tuple[Tensor, Tensor | None, Tensor]:
    """Off-road distances of the predictions [B, K, T] and of the ground truth [B, T] (one lookup)."""
    B, K, T, _ = preds.shape
    pts = preds.reshape(B, K * T, 2)
    if target is not None:
        pts = torch.cat([pts, target.to(preds)], dim=1)
    dist, nonempty = offroad_distance(pts, drivable_wkb, drivable_dist, field_geometry, path, lookup, refinement)
    d_pred = dist[:, : K * T].reshape(B, K, T)
    d_gt = dist[:, K * T :] if target is not None else None
    return d_pred, d_gt, nonempty


# ---------------------------------------------------------------------------------- ORD
def _offroad_distance_update(
    preds: Tensor,
    valid: Tensor | None,
    drivable_wkb: RegionInput,
    drivable_dist: Tensor | None = None,
    field_geometry: RasterGeometry | Mapping[str, Any] | None = None,
    point: Point = "avg",
    path: Path = "fast",
    lookup: FieldLookup | None = None,
    refinement: BoundaryRefinement | None = None,
) -> tuple[Tensor, Tensor]:
    """Sum over actors of the per-actor mean off-road distance, and the number of actors counted.

    Per actor: mean over the K samples and the evaluated timesteps of the predicted points'
    distance to the region. Actors with an empty region or no evaluated point are skipped.
    """
    _check_choice("point", point, ("avg", "final"))
    mask = _point_mask(_check_trajectories(preds, None, valid), point)
    d_pred, _, nonempty = _pred_and_target_distances(
        preds, None, drivable_wkb, drivable_dist, field_geometry, path, lookup, refinement
    )
    n = mask.sum(-1)
    counted = nonempty & (n > 0)
    d = torch.where(mask[:, None], d_pred.double(), 0.0)  # NaN of empty regions masked out too
    per_actor = d.sum((-1, -2)) / (n * preds.shape[1]).clamp(min=1)
    return per_actor[counted].sum(), counted.sum()


def _offroad_distance_compute(total: Tensor, count: Tensor) -> Tensor:
    return _mean_compute(total, count)


# ---------------------------------------------------------------------------------- ORFP
def _offroad_false_positive_update(
    preds: Tensor,
    target: Tensor,
    valid: Tensor | None,
    drivable_wkb: RegionInput,
    drivable_dist: Tensor | None = None,
    field_geometry: RasterGeometry | Mapping[str, Any] | None = None,
    point: Point = "avg",
    path: Path = "fast",
    tolerance: float = 0.0,
    lookup: FieldLookup | None = None,
    refinement: BoundaryRefinement | None = None,
) -> tuple[Tensor, Tensor]:
    """Number of off-road predicted points among the pairs whose ground truth is on-road, and that number of pairs.

    A pair is (actor, sample, evaluated timestep) with a non-empty region and a ground-truth point
    within ``tolerance`` metres of the region; it is a false positive when the predicted point is
    farther than ``tolerance``.
    """
    _check_choice("point", point, ("avg", "final"))
    mask = _point_mask(_check_trajectories(preds, target, valid), point)
    d_pred, d_gt, nonempty = _pred_and_target_distances(
        preds, target, drivable_wkb, drivable_dist, field_geometry, path, lookup, refinement
    )
    gt_on = mask & nonempty[:, None] & (d_gt <= tolerance)  # [B, T]; NaN compares False
    pairs = gt_on[:, None].expand_as(d_pred)
    off = pairs & (d_pred > tolerance)
    return off.sum(), pairs.sum()


def _offroad_false_positive_compute(off: Tensor, pairs: Tensor) -> Tensor:
    """Percentage (0..100) of off-road pairs; NaN when no pair was counted."""
    return 100.0 * _mean_compute(off, pairs)
