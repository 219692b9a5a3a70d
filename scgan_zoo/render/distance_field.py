"""The drivable region's signed distance field and the boundary data that make its lookup exact.

Distance field
--------------
`signed_distance_field` samples the signed distance (metres, negative inside) to the region
boundary at every cell centre of a `RasterGeometry` (default `schema.default_drivable_field`),
exactly (up to float16 storage): the grid is cut into small blocks, each block keeps only the
boundary segments that can be nearest to a point of its cells (a bound from the block centre),
and the point-to-segment distances are evaluated for those. The sign is an exact even-odd
scanline test of the cell centres.

Kink cells and their boundary segments
--------------------------------------
Bilinear interpolation between four cell centres reproduces a distance field exactly where it is
a unit-slope plane (near one straight boundary segment) but sags by up to ~0.4 of a cell on
ridges (points equally far from two parts of the boundary) and near polygon corners. A
*kink cell* (the square between four neighbouring centres) is one whose corner values deviate
from such a plane by more than ``kink_tol`` (`kink_cells`, the same test as the metrics' runtime
`FieldLookup`) and which is not certainly inside the region. `drivable_field` lists them with, per
cell, the boundary segments nearest to its corners; with their neighbours along the ring these are
the candidates whose exact point-segment distance the fast off-road metric uses instead of
interpolating (`scgan_zoo.metrics.functional`).

Segments are stored with the rings oriented so that the region lies on their left (exterior
counter-clockwise, holes clockwise) and carry the *vertex pseudo-normals* at both ends (the sum of
the outward unit normals of the two segments meeting there): a point whose nearest boundary point
is a vertex is outside exactly when it lies on the pseudo-normal's side of that vertex.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry

from scgan_zoo.geometry import RasterGeometry
from scgan_zoo.schema import SEGMENT_COLUMNS, default_drivable_field

KINK_TOL = 0.05
"""Metres: cells whose corner values are not a unit-slope plane within this are kink cells."""

REFINE_MAX_RESOLUTION = 0.5
"""Metres: on coarser fields the corners' nearest segments are not a reliable candidate set (a cell
can hide whole boundary features), so their kink cells are all marked for the exact fallback."""

_SLIVER_AREA = 1e-6  # m^2: rings with less area are degenerate (a union's zero-width slits)

KINK_CORNERS = 4
"""Nearest segments stored per kink cell (one per corner); with their ring neighbours they are the
cell's candidates (see `drivable_field`)."""

# A kink cell's corners (row, col offsets from its top-left centre), whose nearest segments (and
# their ring neighbours) are the cell's candidates.
_CORNERS = np.array([(0, 0), (0, 1), (1, 0), (1, 1)])
_CHUNK = 1024  # candidate pairs per chunk of the field's inner loop (cache-sized)


@dataclass(frozen=True)
class DrivableField:
    """A region's distance field with its kink cells (see the module docstring).

    Attributes:
        dist: float16 [Hd, Wd] signed distance (m, negative inside; +inf everywhere if empty).
        kink_cells: int32 [N] sorted flat index ``row * Wd + col`` of each kink cell's top-left centre.
        kink_segments: int16 (int32 for > 32767 rows) [N, 4]: the row of ``segments`` nearest to each
            corner centre of each kink cell (corners (r, c), (r, c + 1), (r + 1, c), (r + 1, c + 1)),
            or all -1 for a cell that needs the exact (shapely) distance: its candidates touch a vertex
            shared by two rings (where the pseudo-normal side test is ambiguous), or the field is
            coarser than `REFINE_MAX_RESOLUTION`.
        segments: float32 [S, 9], columns `schema.SEGMENT_COLUMNS`: the oriented boundary segments
            from ``a`` to ``a + d`` (region on the left), ``1 / |d|^2`` and the vertex pseudo-normals
            at both ends, actor-frame metres. Each ring is stored as a copy of its last segment, its
            segments in order, and a copy of its first one, so that the rows before and after a
            segment are its neighbours along the ring.
    """

    dist: np.ndarray
    kink_cells: np.ndarray
    kink_segments: np.ndarray
    segments: np.ndarray

    def sample_entries(self) -> dict[str, np.ndarray]:
        """The sample dict entries (`scgan_zoo.schema`): ``drivable_dist``, ``drivable_kink_cells``, ..."""
        return {
            "drivable_dist": self.dist,
            "drivable_kink_cells": self.kink_cells,
            "drivable_kink_segments": self.kink_segments,
            "drivable_segments": self.segments,
        }


# ---------------------------------------------------------------------- boundary segments
def _oriented_rings(region: BaseGeometry) -> list[np.ndarray]:
    """Rings of a polygonal geometry as distinct-vertex arrays [n >= 3, 2], region on their left."""
    rings = []
    for p in shapely.get_parts(shapely.orient_polygons(region)):
        if p.geom_type != "Polygon" or p.is_empty:
            continue
        for ring in (p.exterior, *p.interiors):
            v = shapely.get_coordinates(ring)[:-1]  # drop the closing point
            if len(v):
                v = v[np.any(v != np.roll(v, 1, axis=0), axis=1) | (len(v) == 1)]  # repeated vertices
            x, y = v[:, 0] - v[:1, 0], v[:, 1] - v[:1, 1]
            if len(v) >= 3 and abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))) > 2 * _SLIVER_AREA:
                rings.append(v)  # (zero-area slivers, e.g. from unions, bound nothing: dropped)
    return rings


def boundary_segments(region: BaseGeometry | None) -> tuple[np.ndarray, np.ndarray]:
    """Oriented boundary segments of a region, ring by ring (see `DrivableField.segments`).

    Returns ``(segments float32 [S, 9], real int64 [R])``: ``real`` are the rows that are not the
    wrap-around copies (each boundary segment once).
    """
    rings = [] if region is None or region.is_empty else _oriented_rings(region)
    if not rings:
        return np.zeros((0, len(SEGMENT_COLUMNS)), np.float32), np.zeros(0, np.int64)
    rows, real, start = [], [], 0
    for v in rings:
        n = len(v)
        d = np.roll(v, -1, axis=0) - v
        length = np.hypot(d[:, 0], d[:, 1])[:, None]
        normal = np.stack([d[:, 1], -d[:, 0]], axis=1) / length  # outward
        at_a = normal + np.roll(normal, 1, axis=0)  # vertex i joins segments i - 1 and i
        seg = np.concatenate([v, d, length**-2, at_a, np.roll(at_a, -1, axis=0)], axis=1)
        rows.append(np.concatenate([seg[-1:], seg, seg[:1]]))
        real.append(start + 1 + np.arange(n))
        start += n + 2
    return np.concatenate(rows).astype(np.float32), np.concatenate(real)


# ---------------------------------------------------------------------- segment search
def _point_segment_dist2(px, py, ax, ay, abx, aby, inv_len2) -> np.ndarray:
    """Squared distance of points ``(px, py)`` to segments (start ``a``, direction ``ab``, ``1/|ab|^2``).

    Broadcasts; components are separate arrays so that every operation runs over long contiguous
    rows, and works in place to keep memory traffic low (this is the field's inner loop).
    """
    apx = px - ax
    apy = py - ay
    t = apx * abx
    t += apy * aby
    t *= inv_len2
    np.clip(t, 0.0, 1.0, out=t)
    apx -= t * abx
    apy -= t * aby
    apx *= apx
    apy *= apy
    apx += apy
    return apx


def _slack(size: int) -> float:
    """Twice the half diagonal (cells) of a ``size x size`` block of cell centres, plus rounding.

    A segment nearest to some centre ``q`` of a block is within ``d(centre) + 2 h`` of the block
    centre (``h`` = the half diagonal), so segments beyond that are never nearest to its centres.
    """
    return 2.0 * (size - 1) / 2 * math.sqrt(2.0) + 1e-3


class _SegmentSearch:
    """Candidate boundary segments per tile of cells, for exact nearest-segment queries on a grid.

    Everything is in (row, col) cell units of an ``H x W`` grid, float32. Outer blocks of
    ``4 tile`` cells keep the candidates among all segments, their ``tile x tile`` sub-tiles the
    candidates among those (`_slack`).
    """

    def __init__(self, a: np.ndarray, b: np.ndarray, H: int, W: int, tile: int) -> None:
        self.H, self.W, self.tile = H, W, tile
        a = a.astype(np.float32)
        ab = b.astype(np.float32) - a
        self.ax, self.ay, self.abx, self.aby = (np.ascontiguousarray(v) for v in (a[:, 0], a[:, 1], ab[:, 0], ab[:, 1]))
        len2 = self.abx * self.abx + self.aby * self.aby
        self.inv = np.where(len2 > 0, 1.0 / np.maximum(len2, 1e-12), 0.0).astype(np.float32)

        outer = self.outer = 4 * tile
        nr, nc = self.nr, self.nc = -(-H // outer), -(-W // outer)
        blk_r, blk_c = np.divmod(np.arange(nr * nc), nc)
        cr = (blk_r * outer + (outer - 1) / 2).astype(np.float32)[:, None]
        cc = (blk_c * outer + (outer - 1) / 2).astype(np.float32)[:, None]
        d_blk = np.sqrt(self._dist2(cr, cc, slice(None)))  # [blocks, S]
        blk, seg = np.nonzero(d_blk <= d_blk.min(axis=1, keepdims=True) + _slack(outer))  # grouped by block
        blk_start = np.flatnonzero(np.concatenate([[True], blk[1:] != blk[:-1]]))  # every block has one
        # Sub-tiles: [16, block pairs] distances from each sub-tile centre to its block's candidates.
        sub_r, sub_c = (g.reshape(-1, 1) * tile for g in np.divmod(np.arange(16), 4))
        half = (tile - 1) / 2
        o_r = (blk_r[blk] * outer).astype(np.float32)
        o_c = (blk_c[blk] * outer).astype(np.float32)
        d_tile = np.sqrt(self._dist2(o_r + (sub_r + half).astype(np.float32), o_c + (sub_c + half).astype(np.float32), seg))
        d_min = np.minimum.reduceat(np.ascontiguousarray(d_tile.T), blk_start, axis=0)  # [blocks, 16]
        keep = d_tile <= d_min[blk].T + _slack(tile)
        # Kept (sub-tile, pair) in (sub-tile, block, segment) order: grouped by tile key = sub * blocks + block.
        sub, pair = np.nonzero(keep)
        self.key = sub * (nr * nc) + blk[pair]
        self.seg = seg[pair]
        self.tr = (o_r[pair] + sub_r[sub, 0]).astype(np.float32)  # tile origin (row, col)
        self.tc = (o_c[pair] + sub_c[sub, 0]).astype(np.float32)
        self.group = np.flatnonzero(np.concatenate([[True], self.key[1:] != self.key[:-1]]))  # one per tile
        self.group_key = self.key[self.group]

    def _dist2(self, pr: np.ndarray, pc: np.ndarray, seg: slice | np.ndarray) -> np.ndarray:
        return _point_segment_dist2(pr, pc, self.ax[seg], self.ay[seg], self.abx[seg], self.aby[seg], self.inv[seg])

    def cell_distances(self) -> tuple[np.ndarray, np.ndarray]:
        """Distance (cells) from every cell centre to the nearest segment, float32 [H, W], and the
        index of that segment, int64 [H, W].

        The candidate's position in its tile's list rides in the low bits of the squared distance's
        float32 bit pattern (which, for non-negative floats, orders like the floats), so one minimum
        finds both. That costs the squared distances ``2**-(23 - bits)`` relative precision (``bits``
        for the tile with the most candidates; 6 mm at 100 m with 1024), below the float16 storage's
        31 mm there; with more candidates (very dense boundaries) float64 patterns are used.
        """
        tile, seg, group = self.tile, self.seg, self.group
        # Cells: [tile * tile, pairs] squared distances (long rows), min over each tile's candidates,
        # in chunks of whole tiles that stay in cache. (reduceat is much faster over the rows of a
        # [pairs, cells] array than along [cells, pairs] rows, hence the transpose.)
        u, v = (g.reshape(-1, 1).astype(np.float32) for g in np.divmod(np.arange(tile * tile), tile))
        stride = max(1, _CHUNK * len(group) // len(seg))  # tiles per chunk
        cuts = np.append(np.arange(0, len(group), stride), len(group))
        starts_pair = np.append(group, len(seg))
        position = np.arange(len(seg)) - np.repeat(group, np.diff(starts_pair))
        bits = max(1, int(position.max()).bit_length())
        wide = bits > 10
        pattern, as_float = (np.int64, np.float64) if wide else (np.int32, np.float32)
        position = position.astype(pattern)
        low = pattern((1 << bits) - 1)
        d2_cells = np.empty((len(group), tile * tile), dtype=pattern)
        for g0, g1 in zip(cuts[:-1], cuts[1:], strict=True):
            p0, p1 = starts_pair[g0], starts_pair[g1]
            d2 = self._dist2(self.tr[p0:p1] + u, self.tc[p0:p1] + v, seg[p0:p1])
            d2 = (d2.astype(np.float64) if wide else d2).view(pattern)
            d2 &= ~low
            d2 |= position[p0:p1]
            d2_cells[g0:g1] = np.minimum.reduceat(np.ascontiguousarray(d2.T), group[g0:g1] - p0, axis=0)
        index = seg[group[:, None] + (d2_cells & low)]
        d2_cells = (d2_cells & ~low).view(as_float).astype(np.float32)
        # [sub_r, sub_c, block_r, block_c, u, v] -> grid rows (block_r, sub_r, u), cols (block_c, sub_c, v).
        nr, nc, outer = self.nr, self.nc, self.outer

        def to_grid(a: np.ndarray) -> np.ndarray:
            return a.reshape(4, 4, nr, nc, tile, tile).transpose(2, 0, 4, 3, 1, 5).reshape(nr * outer, nc * outer)[: self.H, : self.W]

        return np.sqrt(to_grid(d2_cells)), to_grid(index)


def _inside_cells(a: np.ndarray, b: np.ndarray, H: int, W: int) -> np.ndarray:
    """Even-odd point-in-polygon test of every cell centre of an ``H x W`` grid, ``bool [H, W]``.

    ``a``/``b``: segment ends ``[S, 2]`` in (row, col) cell units of all rings (holes included).
    A scanline crossing count: each segment crossing row ``k`` (half-open in rows) toggles the
    parity of the cells to the right of the crossing.
    """
    r0, c0, r1, c1 = a[:, 0], a[:, 1], b[:, 0], b[:, 1]
    lo = np.clip(np.ceil(np.minimum(r0, r1)), 0, H).astype(np.int64)
    hi = np.clip(np.ceil(np.maximum(r0, r1)), 0, H).astype(np.int64)  # rows lo <= k < hi
    n = np.maximum(hi - lo, 0)
    seg = np.repeat(np.arange(len(a)), n)
    k = np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n) + lo[seg]
    x = c0[seg] + (k - r0[seg]) * (c1[seg] - c0[seg]) / (r1[seg] - r0[seg])
    j = np.clip(np.ceil(x), 0, W).astype(np.int64)
    toggles = np.bincount(k * (W + 1) + j, minlength=H * (W + 1)).reshape(H, W + 1)[:, :W]
    return (np.cumsum(toggles, axis=1) & 1).astype(bool)


# ---------------------------------------------------------------------- public API
def _check_inputs(region: BaseGeometry | None, field: RasterGeometry | None, tile: int) -> RasterGeometry:
    if tile < 1:
        raise ValueError(f"signed_distance_field: tile must be >= 1 cell, got {tile}")
    if region is not None and not region.is_empty and region.geom_type not in ("Polygon", "MultiPolygon", "GeometryCollection"):
        raise ValueError(f"signed_distance_field: region must be polygonal, got {region.geom_type}")
    return field if field is not None else default_drivable_field()


def _signed_field(table: np.ndarray, real: np.ndarray, field: RasterGeometry, tile: int) -> tuple[np.ndarray, np.ndarray | None]:
    """The signed field of the boundary (`boundary_segments` output) and the index (into ``real``)
    of each cell centre's nearest segment, int64 [H, W] (None for an empty region)."""
    H, W = field.height, field.width
    if len(real) == 0:
        return np.full((H, W), np.inf, dtype=np.float16), None
    # Each segment ends exactly where the next row starts: the scanline's parity needs rings whose
    # consecutive segments share their vertices bit for bit (a + d need not round to it).
    a = field.to_pixel(table[real, 0:2].astype(np.float64))
    b = field.to_pixel(table[real + 1, 0:2].astype(np.float64))
    dist, index = _SegmentSearch(a, b, H, W, tile).cell_distances()
    dist_m = dist * np.float32(field.resolution)
    inside = _inside_cells(a, b, H, W)
    return np.where(inside, -dist_m, dist_m).astype(np.float16), index


def signed_distance_field(
    region: BaseGeometry | None, field: RasterGeometry | None = None, tile: int = 4
) -> np.ndarray:
    """Signed distance (m) from each cell centre of ``field`` to the boundary of ``region``.

    Exact (float32 arithmetic, then float16 storage): see the module docstring.

    Args:
        region: polygonal shapely geometry in the actor frame (metres), e.g. from
            `scgan_zoo.render.drivable.to_actor_frame`.
        field: the grid (default `schema.default_drivable_field`); cell ``(row, col)`` is at
            ``field.to_actor((row, col))``.
        tile: sub-block size in cells (a speed knob only).

    Returns:
        ``float16 [field.height, field.width]``: negative inside the region, positive outside,
        ``+inf`` everywhere when the region is empty.
    """
    field = _check_inputs(region, field, tile)
    return _signed_field(*boundary_segments(region), field, tile)[0]


def _at_shared_vertex(segments: np.ndarray, real: np.ndarray) -> np.ndarray:
    """Rows [S] bool of segments with an end at a vertex that also belongs to another ring, or to its
    own ring twice (rings touching at a point: valid, e.g. from unions, but the side of such a
    vertex is not given by one pseudo-normal)."""
    start = np.ascontiguousarray(segments[:, 0:2]).view(np.complex64)[:, 0]  # one value per point
    end = np.ascontiguousarray(segments[:, 0:2] + segments[:, 2:4]).view(np.complex64)[:, 0]
    values, counts = np.unique(start[real], return_counts=True)  # each vertex starts one real segment per ring pass
    crowded = values[counts > 1]
    if not len(crowded):
        return np.zeros(len(segments), bool)
    return np.isin(start, crowded) | np.isin(end, crowded)


def kink_cells(dist: np.ndarray, resolution: float, kink_tol: float = KINK_TOL) -> np.ndarray:
    """Kink cells of a signed distance field [H, W] (see the module docstring): bool [H - 1, W - 1].

    Cell ``(r, c)`` is the square between centres ``(r, c)`` and ``(r + 1, c + 1)``. It is a kink cell
    when its corner values deviate from a unit-slope plane by more than ``kink_tol`` metres: the
    twist ``|f00 - f01 - f10 + f11|`` (how far the fourth corner misses the plane through the other
    three; a ridge or corner inside the cell makes the interpolation sag by up to about half of it)
    or ``sqrt(1 - |gradient|^2) * resolution / 2`` (a kink between two unit-slope sides leaves a
    gradient of norm cos(a); the slope lost, sin(a), times half a cell bounds the sag). Cells whose
    corners are all deeper inside than half a cell diagonal are not kink cells: the field being
    1-Lipschitz, every point of the cell is inside. Fields of empty regions (+inf) have none.
    With the default 0.05 m, interpolation in the other cells stayed within 0.055 m of the exact
    distance on the test regions (`tests/render/test_distance_field.py`).
    """
    f = dist.astype(np.float32)
    f00, f01, f10, f11 = f[:-1, :-1], f[:-1, 1:], f[1:, :-1], f[1:, 1:]
    with np.errstate(invalid="ignore"):  # inf - inf of empty fields
        top, bottom = f01 - f00, f11 - f10  # along the columns
        left, right = f10 - f00, f11 - f01  # along the rows
        twist = np.abs(bottom - top)
        grad2 = ((left + right) ** 2 + (top + bottom) ** 2) / (2 * resolution) ** 2
        # sqrt(1 - grad2) * resolution / 2 > kink_tol, without the square root:
        kink = (twist > kink_tol) | (grad2 < 1 - (2 * kink_tol / resolution) ** 2)
    deep = np.maximum(np.maximum(f00, f01), np.maximum(f10, f11)) < -math.sqrt(0.5) * resolution
    return kink & ~deep & np.isfinite(f00)


def drivable_field(
    region: BaseGeometry | None, field: RasterGeometry | None = None, kink_tol: float = KINK_TOL, tile: int = 4
) -> DrivableField:
    """The signed distance field of ``region`` on ``field`` with its kink cells' candidate segments.

    Same arguments as `signed_distance_field` plus ``kink_tol`` (`kink_cells`). A kink cell's
    candidates are the segments nearest to its four corner centres (stored) and, for each, the
    previous and next segment along its ring (the rows around it in ``segments``: a point's nearest
    segment may be a short one between those of the corners). On the test regions, the benchmark's
    lane unions and the Argoverse 2 sample's regions the distance to the nearest candidate was within
    0.06 m of shapely's at every sampled point of the kink cells, and exact at nearly all of them
    (`tests/render/test_distance_field.py`); three boundary parts meeting near one cell can still
    hide the nearest one (0.15 m in a constructed case). Cells whose candidates touch a vertex shared
    by two rings, and all kink cells of fields coarser than `REFINE_MAX_RESOLUTION`, are marked for
    the exact path (all -1).
    """
    field = _check_inputs(region, field, tile)
    segments, real = boundary_segments(region)
    dist, nearest = _signed_field(segments, real, field, tile)
    W = field.width
    cells = np.flatnonzero(kink_cells(dist, field.resolution, kink_tol)) if nearest is not None else np.zeros(0, np.int64)
    r, c = np.divmod(cells, W - 1)
    index_dtype = np.int16 if len(segments) <= np.iinfo(np.int16).max else np.int32
    kink_segments = np.zeros((len(cells), KINK_CORNERS), dtype=index_dtype)
    if len(cells):
        corner = (r[:, None] + _CORNERS[:, 0]) * W + (c[:, None] + _CORNERS[:, 1])  # [N, 4] flat centre index
        rows = real[nearest.reshape(-1)[corner]]
        shared = _at_shared_vertex(segments, real)  # [S] per row
        exact = shared[rows - 1].any(1) | shared[rows].any(1) | shared[rows + 1].any(1)
        if field.resolution > REFINE_MAX_RESOLUTION:
            exact[:] = True
        rows[exact] = -1
        kink_segments[:] = rows
    return DrivableField(
        dist=dist,
        kink_cells=(r * W + c).astype(np.int32),
        kink_segments=kink_segments,
        segments=segments,
    )
