"""The dataset statistics against hand-computed values on tiny inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely

from scgan_zoo.data.statistics import (
    future_kinematics,
    lane_curvatures,
    lane_widths,
    neighbour_counts,
    queued,
    raster_shares,
    region_shape,
    share,
    summary,
)
from scgan_zoo.render.scene_raster import CROSSWALK, ROAD
from scgan_zoo.scene import LaneSegment, Map


def test_summary_and_share():
    s = summary(np.array([1.0, 2.0, 3.0, 4.0, np.nan]), percentiles=(50, 100))
    assert s == {"n": 4, "mean": 2.5, "p50": 2.5, "p100": 4.0}
    assert summary([], percentiles=(50,)) == {"n": 0, "mean": None, "p50": None}
    assert share(np.array([True, False, False, False])) == 0.25 and share(np.array([], dtype=bool)) is None


def test_future_kinematics_of_an_accelerating_line_and_a_circle():
    dt = 0.5
    # straight along x: steps of 1, 2, 3 m -> segment speeds 2, 4, 6 m/s, accelerations 4, 4 m/s^2
    k = future_kinematics(np.array([[[1.0, 0.0], [3.0, 0.0], [6.0, 0.0]]]), dt)
    np.testing.assert_allclose(k["speeds"], [[2.0, 4.0, 6.0]])
    np.testing.assert_allclose(k["accelerations"], [[4.0, 4.0]])
    np.testing.assert_allclose(k["yaw_rates"], [[0.0, 0.0]], atol=1e-12)
    assert k["final_heading"][0] == 0.0
    # chords of a left circle of radius R starting along +x: each chord turns by the step angle
    R, step = 10.0, math.radians(10)
    angles = step * np.arange(1, 4)
    pts = np.stack([R * np.sin(angles), R - R * np.cos(angles)], axis=-1)[None]
    k = future_kinematics(pts, dt)
    chord = 2 * R * math.sin(step / 2)
    np.testing.assert_allclose(k["yaw_rates"], [[step / dt, step / dt]])
    np.testing.assert_allclose(k["curvatures"], [[step / chord, step / chord]])  # ~1/R for small steps
    assert abs(k["curvatures"][0, 0] - 1 / R) < 1e-3
    np.testing.assert_allclose(k["final_heading"], [2.5 * step])  # the last chord's direction
    # a stop: steps shorter than min_step have no heading
    k = future_kinematics(np.array([[[0.1, 0.0], [0.15, 0.0], [2.0, 0.0]]]), dt, min_step=0.5)
    assert np.isnan(k["yaw_rates"]).all() and k["final_heading"][0] == 0.0
    with pytest.raises(ValueError, match=r"\[N, T, 2\]"):
        future_kinematics(np.zeros((3, 2)), dt)


def _state(x, y, v):
    s = np.zeros(6)
    s[[0, 1, 2]] = x, y, v
    return s


def test_queued_needs_a_slow_target_and_a_slow_actor_right_ahead():
    N, M, S = 4, 2, 2
    history = np.zeros((N, S, 6))
    neighbors = np.zeros((N, M, S, 6))
    valid = np.zeros((N, M, S), dtype=bool)
    history[:, -1] = _state(0, 0, 0.3)
    history[3, -1] = _state(0, 0, 5.0)  # target 3 drives
    neighbors[0, 0, -1], valid[0, 0, -1] = _state(8.0, 0.5, 0.1), True  # slow, ahead: queued
    neighbors[1, 0, -1], valid[1, 0, -1] = _state(8.0, 3.0, 0.1), True  # next lane
    neighbors[1, 1, -1], valid[1, 1, -1] = _state(-6.0, 0.0, 0.1), True  # behind
    neighbors[2, 0, -1], valid[2, 0, -1] = _state(10.0, 0.0, 6.0), True  # ahead but moving
    neighbors[3, 0, -1], valid[3, 0, -1] = _state(8.0, 0.0, 0.0), True
    np.testing.assert_array_equal(queued(history, neighbors, valid), [True, False, False, False])
    valid[0, 0, -1] = False
    assert not queued(history, neighbors, valid)[0]
    np.testing.assert_array_equal(neighbour_counts(neighbors, valid), [0, 2, 1, 1])
    np.testing.assert_array_equal(neighbour_counts(neighbors, valid, radius=7.0), [0, 1, 0, 0])


def test_raster_shares_count_the_colours():
    r = np.zeros((4, 5, 3), dtype=np.uint8)
    r[0] = ROAD  # 5 road pixels
    r[1, :2] = (255, 128, 255)  # 2 centreline pixels
    r[2, 0] = CROSSWALK
    r[3, 0] = (255, 0, 0)  # the target
    r[3, 1] = (172, 45, 45)  # its anti-aliased edge over road: not a centreline
    r[3, 2] = (122, 122, 131)  # a 25 % edge of a 45-degree centreline (218, 218, 255) over road
    r[3, 4] = (103, 103, 106)  # its 10 % edge: too faint
    r[3, 3] = (172, 109, 172)  # half of an aligned centreline (255, 128, 255) over road
    assert raster_shares(r) == {"drivable": 13 / 20, "centreline": 4 / 20, "crosswalk": 1 / 20}


def test_region_shape_of_a_box_and_of_two_parts():
    s = region_shape(shapely.box(-5.0, -2.0, 30.0, 6.0))
    assert s == {"area": 35.0 * 8.0, "ahead": 30.0, "behind": 5.0, "left": 6.0, "right": 2.0, "parts": 1.0}
    two = shapely.union(shapely.box(2.0, 1.0, 4.0, 3.0), shapely.box(10.0, 1.0, 11.0, 2.0))
    s = region_shape(two)
    assert s["area"] == 5.0 and s["parts"] == 2.0 and s["behind"] == 0.0 and s["right"] == 0.0
    assert region_shape(None)["area"] == 0.0 and region_shape(shapely.Polygon())["parts"] == 0.0


def _lane(i, centre, width, intersection=False, lane_type="VEHICLE"):
    c = np.asarray(centre, dtype=float)
    d = np.gradient(c, axis=0)
    n = np.stack([-d[:, 1], d[:, 0]], axis=1) / np.linalg.norm(d, axis=1, keepdims=True)
    return LaneSegment(i, c, c + n * width / 2, c - n * width / 2, lane_type=lane_type, is_intersection=intersection)


def test_lane_widths_and_curvatures():
    straight = _lane(1, [[0, 0], [10, 0], [20, 0]], 3.5)
    theta = np.linspace(0, math.pi / 2, 30)
    arc = _lane(2, np.stack([20 * np.sin(theta), 20 - 20 * np.cos(theta)], axis=1), 3.0)
    connector = _lane(3, [[0, 0], [5, 5]], 9.0, intersection=True)
    bike = _lane(4, [[0, 0], [1, 0]], 1.5, lane_type="BIKE")
    m = Map(lanes={ln.id: ln for ln in (straight, arc, connector, bike)})
    widths = lane_widths(m)
    assert widths[0] == pytest.approx(3.5) and widths[1] == pytest.approx(3.0, abs=0.01) and len(widths) == 2
    assert len(lane_widths(m, intersection=None)) == 3 and len(lane_widths(m, lane_type=None, intersection=None)) == 4
    curv = lane_curvatures(m)
    chord_length = 29 * 2 * 20 * math.sin(theta[1] / 2)  # the polyline's length
    assert curv[0] == 0.0 and curv[1] == pytest.approx((math.pi / 2 - theta[1]) / chord_length, rel=1e-6)
    # (the turn between the first and last chord is 90 degrees less one chord's angle; ~1/R)
    assert abs(curv[1] - 1 / 20) < 3e-3
