"""Drivable regions: decoding the actors' polygons and the exact (shapely) off-road distance."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import shapely
import torch
from torch import Tensor

from scgan_zoo.geometry import RasterGeometry
from scgan_zoo.schema import default_drivable_field

_POLYGONAL = {shapely.GeometryType.POLYGON, shapely.GeometryType.MULTIPOLYGON}
_BYTES = (bytes, bytearray, memoryview)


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
