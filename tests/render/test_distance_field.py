"""The drivable region's signed distance field, its kink cells and their boundary segments."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
import torch

from scgan_zoo.geometry import RasterGeometry
from scgan_zoo.render.distance_field import (
    _CORNERS,
    KINK_CORNERS,
    _SegmentSearch,
    boundary_segments,
    drivable_field,
    kink_cells,
    signed_distance_field,
)
from scgan_zoo.schema import SEGMENT_COLUMNS

W = 3.5  # lane width
FIELD = RasterGeometry(height=48, width=40, resolution=0.5, origin=(16, 20))


def junction() -> shapely.Geometry:
    """A T-junction with a notch (sharp reflex corner) and a hole: ridges, corners, both ring kinds."""
    road = shapely.box(-6, -2, 16, 2)
    branch = shapely.Polygon([(4, 2), (8, 2), (14, 9), (11, 10)])
    square = shapely.box(-4, -9, 3, -3).difference(shapely.box(-2, -7, 1, -5))  # with a hole
    return shapely.union_all([road, branch, square])


def brute_nearest(segments: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Distance [n, S] from points to every segment, float64, one segment at a time."""
    a = segments[:, 0:2].astype(np.float64)
    d = segments[:, 2:4].astype(np.float64)
    out = np.empty((len(xy), len(a)))
    for s in range(len(a)):
        t = np.clip(((xy - a[s]) @ d[s]) / (d[s] @ d[s]), 0, 1)
        out[:, s] = np.hypot(*(xy - a[s] - t[:, None] * d[s]).T)
    return out


def naive_sdf(region, field: RasterGeometry) -> np.ndarray:
    rc = np.stack(np.meshgrid(np.arange(field.height), np.arange(field.width), indexing="ij"), -1).reshape(
        -1, 2
    )
    xy = field.to_actor(rc.astype(np.float64))
    pts = [shapely.Point(p) for p in xy]
    d = np.array([region.boundary.distance(p) for p in pts])
    inside = np.array([region.contains(p) for p in pts])
    return np.where(inside, -d, d).reshape(field.height, field.width)


@pytest.mark.parametrize(("offset", "tile"), [(0.0, 4), (12.0, 4), (12.0, 3), (0.0, 1)])
def test_signed_distance_field_matches_naive(offset, tile):
    # A curved region with a hole; with offset 12 part of it lies off the field.
    arc = shapely.LineString(
        [(10 * math.cos(a), 10 * math.sin(a) - offset) for a in np.linspace(-1.2, 1.7, 30)]
    )
    region = shapely.union_all(
        [
            arc.buffer(2.0),
            shapely.box(-4, -3 - offset, 2, 3 - offset).difference(
                shapely.box(-2, -1 - offset, 0, 1 - offset)
            ),
        ]
    )
    field = RasterGeometry(height=48, width=40, resolution=0.5, origin=(16, 20))
    sdf = signed_distance_field(region, field, tile=tile)
    ref = naive_sdf(region, field)
    assert sdf.dtype == np.float16 and sdf.shape == (48, 40)
    assert (ref < 0).any() and (ref > 0).any()
    flipped = (sdf < 0) != (ref < 0)
    assert not flipped.any() or np.abs(ref[flipped]).max() < 1e-3
    # Exact up to float16 rounding (relative 2**-11).
    np.testing.assert_allclose(sdf.astype(np.float64), ref, rtol=2**-10, atol=1e-4)


def test_signed_distance_field_straight_road_analytic():
    region = shapely.box(-50, -W / 2, 50, W / 2)  # a straight lane through the actor, along x
    field = RasterGeometry(height=20, width=16, resolution=0.5, origin=(10, 8))
    sdf = signed_distance_field(region, field).astype(np.float64)
    y = field.to_actor(np.stack(np.meshgrid(np.arange(20), np.arange(16), indexing="ij"), -1).astype(float))[
        ..., 1
    ]
    np.testing.assert_allclose(sdf, np.abs(y) - W / 2, atol=5e-3)


def test_boundary_segments_orientation_normals_and_neighbours():
    region = shapely.Polygon([(0, 0), (0, 2), (4, 2), (4, 0)])  # given clockwise
    table, real = boundary_segments(region)
    assert table.dtype == np.float32 and table.shape == (6, len(SEGMENT_COLUMNS))
    np.testing.assert_array_equal(real, [1, 2, 3, 4])
    np.testing.assert_array_equal(table[0], table[4])  # wrap-around copies of the last ...
    np.testing.assert_array_equal(table[5], table[1])  # ... and the first segment
    segs = table[real]
    a, d, inv, na = segs[:, 0:2], segs[:, 2:4], segs[:, 4], segs[:, 5:7]
    # Region on the left of each segment: the centre is left of every directed edge.
    centre = np.array([2.0, 1.0])
    cross = d[:, 0] * (centre - a)[:, 1] - d[:, 1] * (centre - a)[:, 0]
    assert (cross > 0).all()
    np.testing.assert_allclose(inv, 1 / (d**2).sum(1), rtol=1e-6)
    # Pseudo-normals at the square's corners: the sum of the two outward unit normals.
    for i in range(4):
        outward = np.sign(a[i] - centre)
        np.testing.assert_allclose(na[i], outward, atol=1e-6)
        np.testing.assert_allclose(table[real[i] - 1, 7:9], outward, atol=1e-6)  # previous row ends there
    # The rows around a segment are its ring neighbours: the next one starts where it ends.
    np.testing.assert_array_equal(table[real + 1, 0:2], a + d)
    np.testing.assert_array_equal(table[real - 1, 0:2] + table[real - 1, 2:4], a)


def test_boundary_segments_holes_repeats_and_empty():
    outer = [(0, 0), (10, 0), (10, 10), (0, 10)]
    hole = [(4, 4), (4, 4), (6, 4), (6, 6), (4, 6)]  # a repeated vertex
    table, real = boundary_segments(shapely.Polygon(outer, [hole]))
    segs = table[real]
    assert len(segs) == 8 and len(table) == 12 and (np.hypot(segs[:, 2], segs[:, 3]) > 0).all()
    # Hole segments also keep the region (outside the hole) on their left: (5, 5) is on the right.
    a, d = segs[4:, 0:2], segs[4:, 2:4]
    cross = d[:, 0] * (5 - a[:, 1]) - d[:, 1] * (5 - a[:, 0])
    assert (cross < 0).all()
    np.testing.assert_array_equal(table[real[4] - 1], table[real[7]])  # the hole's ring wraps on itself
    empty, real = boundary_segments(shapely.Polygon())
    assert empty.shape == (0, len(SEGMENT_COLUMNS)) and real.shape == (0,)
    assert boundary_segments(None)[0].shape == (0, len(SEGMENT_COLUMNS))


@pytest.mark.parametrize("tile", [1, 3, 4])
def test_segment_search_distances_and_nearest_segments_match_brute_force(tile):
    region = junction()
    table, real = boundary_segments(region)
    segs = table[real]
    start = segs[:, 0:2].astype(np.float64)
    a, b = FIELD.to_pixel(start), FIELD.to_pixel(start + segs[:, 2:4])
    dist, nearest = _SegmentSearch(a, b, FIELD.height, FIELD.width, tile).cell_distances()
    rc = np.stack(np.meshgrid(np.arange(FIELD.height), np.arange(FIELD.width), indexing="ij"), -1).reshape(-1, 2)
    brute = brute_nearest(segs, FIELD.to_actor(rc.astype(float)))
    np.testing.assert_allclose(dist.ravel() * FIELD.resolution, brute.min(1), atol=1e-4)
    np.testing.assert_allclose(brute[np.arange(len(rc)), nearest.ravel()], brute.min(1), atol=1e-4)


def test_kink_cells_none_on_a_straight_edge_and_none_when_empty():
    region = shapely.box(-50, -W / 2, 50, W / 2)
    field = RasterGeometry(height=20, width=16, resolution=0.5, origin=(10, 8))
    assert not kink_cells(signed_distance_field(region, field), field.resolution).any()
    empty = signed_distance_field(shapely.Polygon(), field)
    assert not kink_cells(empty, field.resolution).any()
    out = drivable_field(shapely.Polygon(), field)
    assert out.kink_cells.shape == (0,) and out.kink_segments.shape == (0, KINK_CORNERS)
    assert out.segments.shape == (0, len(SEGMENT_COLUMNS)) and np.isinf(out.dist).all()


def test_bilinear_lookup_is_accurate_outside_kink_cells():
    # The property the fast off-road metric relies on: where a cell is not a kink cell, bilinear
    # interpolation of the stored field stays within the tolerance (plus float16 rounding).
    region = junction()
    dist = signed_distance_field(region, FIELD)
    kink = kink_cells(dist, FIELD.resolution, 0.05)
    assert 0 < kink.mean() < 0.5
    rng = np.random.default_rng(1)
    rc = rng.uniform([0, 0], [FIELD.height - 1, FIELD.width - 1], size=(40000, 2))
    r0 = np.minimum(np.floor(rc).astype(int), [FIELD.height - 2, FIELD.width - 2])
    fr, fc = (rc - r0).T
    f = dist.astype(np.float64)
    i, j = r0.T
    value = (1 - fr) * ((1 - fc) * f[i, j] + fc * f[i, j + 1]) + fr * ((1 - fc) * f[i + 1, j] + fc * f[i + 1, j + 1])
    xy = FIELD.to_actor(rc)
    exact = shapely.distance(region, shapely.points(xy))
    err = np.abs(np.maximum(value, 0) - exact)
    trusted = ~kink[i, j]
    assert err[trusted].max() <= 0.06
    assert err[~trusted].max() > 0.06  # the kink cells are the ones that need more


def test_drivable_field_stores_the_corners_nearest_segments():
    region = junction()
    out = drivable_field(region, FIELD)
    np.testing.assert_array_equal(out.dist, signed_distance_field(region, FIELD))
    Wd = FIELD.width
    assert out.kink_cells.dtype == np.int32 and np.all(np.diff(out.kink_cells) > 0)
    expected = np.flatnonzero(kink_cells(out.dist, FIELD.resolution))
    r, c = np.divmod(expected, Wd - 1)
    np.testing.assert_array_equal(out.kink_cells, r * Wd + c)
    assert out.kink_segments.dtype == np.int16 and out.kink_segments.shape == (len(r), KINK_CORNERS)
    corners = (np.stack([r, c], 1)[:, None] + _CORNERS[None]).reshape(-1, 2)
    dist = brute_nearest(out.segments, FIELD.to_actor(corners.astype(float))).reshape(len(r), 4, -1)
    near = out.kink_segments.astype(int)
    np.testing.assert_allclose(np.take_along_axis(dist, near[..., None], 2)[..., 0], dist.min(2), atol=1e-4)
    _, real = boundary_segments(region)
    assert np.isin(near, real).all()  # real rows, so the rows around them are their ring neighbours


def test_kink_cell_candidates_give_the_exact_distance():
    # The documented accuracy: within 0.06 m everywhere in the kink cells, exact almost everywhere.
    from scgan_zoo.metrics.functional import segment_distance

    region = junction()
    out = drivable_field(region, FIELD)
    r, c = np.divmod(out.kink_cells, FIELD.width)
    rng = np.random.default_rng(3)
    k = rng.integers(0, len(r), 20000)
    rc = np.stack([r[k], c[k]], 1) + rng.random((len(k), 2))
    xy = FIELD.to_actor(rc)
    near = torch.from_numpy(out.kink_segments[k].astype(np.int64))
    cand = torch.from_numpy(out.segments)[torch.cat([near - 1, near, near + 1], dim=1)]
    got = segment_distance(torch.from_numpy(xy).float(), cand).double().numpy()
    err = np.abs(got - shapely.distance(region, shapely.points(xy)))
    assert err.max() <= 0.06 and np.mean(err > 1e-3) < 0.01


def test_kink_cells_skip_cells_certainly_inside():
    # A wide square: its interior ridges (the diagonals) are deep inside, so they are not kink
    # cells; the outside corners are (the field bends round them).
    region = shapely.box(-8, -8, 8, 8)
    field = RasterGeometry(height=48, width=48, resolution=0.5, origin=(24, 24))
    dist = signed_distance_field(region, field)
    kink = kink_cells(dist, field.resolution)
    corner = dist[:-1, :-1] < -math.sqrt(0.5) * field.resolution
    deep = corner & (dist[1:, 1:] < -1) & (dist[:-1, 1:] < -1) & (dist[1:, :-1] < -1)
    assert kink.any() and not kink[deep].any()


def test_runtime_kink_test_of_the_metrics_flags_the_same_cells():
    # Without stored kink cells, the fast metric path applies the same test at run time.
    from scgan_zoo.metrics.functional import FieldLookup, fast_offroad_distance

    region = junction()
    dist = signed_distance_field(region, FIELD)
    rc = np.stack(np.meshgrid(np.arange(FIELD.height - 1), np.arange(FIELD.width - 1), indexing="ij"), -1)
    centres = torch.from_numpy(FIELD.to_actor(rc.reshape(-1, 2) + 0.5)).float()[None]
    field = torch.from_numpy(dist.astype(np.float32))[None]
    _, _, fallback = fast_offroad_distance(centres, field, FIELD, [region], FieldLookup(), return_fallback=True)
    np.testing.assert_array_equal(fallback[0].numpy(), kink_cells(dist, FIELD.resolution).ravel())


def test_dense_boundaries_with_many_candidates_per_tile():
    # A finely sampled circle: over 1024 candidate segments per tile near its centre, where the
    # candidate's position no longer fits the float32 pattern's spare bits (float64 patterns then).
    circle = shapely.Point(0.0, 0.0).buffer(6.0, quad_segs=1200)
    field = RasterGeometry(height=24, width=24, resolution=0.5, origin=(12, 12))
    out = drivable_field(circle, field)
    rc = np.stack(np.meshgrid(np.arange(24), np.arange(24), indexing="ij"), -1).reshape(-1, 2)
    xy = field.to_actor(rc.astype(float))
    exact = np.where(shapely.contains_xy(circle, xy[:, 0], xy[:, 1]), -1, 1) * shapely.distance(
        circle.boundary, shapely.points(xy)
    )
    np.testing.assert_allclose(out.dist.astype(np.float64).ravel(), exact, rtol=2**-10, atol=1e-3)


def test_rings_touching_at_a_vertex_leave_their_kink_cells_to_the_exact_path():
    # A U of boxes closed by two triangles meeting at (-1, 5): the hole touches the shell there.
    u = shapely.union_all([shapely.box(-6, -6, 4, -3), shapely.box(-6, -3, -3, 5), shapely.box(1, -3, 4, 5)])
    region = shapely.union_all([u, shapely.Polygon([(-3, 5), (-1, 5), (-3, 8)]), shapely.Polygon([(-1, 5), (1, 5), (1, 8)])])
    out = drivable_field(region, FIELD)
    marked = (out.kink_segments < 0).all(1)
    assert marked.any() and not (out.kink_segments[~marked] < 0).any()
    r, c = np.divmod(out.kink_cells[marked], FIELD.width)
    near = FIELD.to_actor(np.stack([r, c], 1).astype(float) + 0.5)
    assert np.hypot(near[:, 0] + 1, near[:, 1] - 5).min() < 1.0  # the marked cells surround (-1, 5)


def test_coarse_fields_mark_every_kink_cell_and_slivers_are_dropped():
    coarse = RasterGeometry(height=24, width=20, resolution=2.0, origin=(8, 10))
    out = drivable_field(junction(), coarse)
    assert len(out.kink_cells) and (out.kink_segments < 0).all()
    sliver = shapely.Polygon([(0, 0), (10, 0), (10, 10), (0, 10)], [[(4, 4), (6, 4), (4, 4 + 1e-9)]])
    table, real = boundary_segments(sliver)
    assert len(real) == 4  # only the shell: the zero-area hole bounds nothing
