"""Drivable region (lane-graph walk, fallbacks) on hand-made maps."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely

from scgan_zoo.geometry import RasterGeometry
from scgan_zoo.render.distance_field import signed_distance_field
from scgan_zoo.render.drivable import DrivableRegionFinder, to_actor_frame
from scgan_zoo.scene import LaneSegment, Map

W = 3.5  # lane width


def straight_lane(lane_id: int, x0: float, x1: float, y: float, **kw) -> LaneSegment:
    """A lane along the line at ``y`` from ``x0`` to ``x1`` (driving towards x1), 5 points."""
    x = np.linspace(x0, x1, 5)
    sign = 1.0 if x1 > x0 else -1.0
    cl = np.stack([x, np.full(5, y)], -1)
    return LaneSegment(lane_id, cl, cl + [0, sign * W / 2], cl - [0, sign * W / 2], **kw)


def highway() -> Map:
    """Lanes 1 -> 2 -> 3 along +x (20 m each) at y=0, left neighbours 11 -> 12 -> 13 at y=3.5,
    an opposite lane 21 at y=-3.5; lane 3's successor 999 is missing from the map."""
    lanes = [
        straight_lane(1, 0, 20, 0, successors=[2], left_neighbor=11),
        straight_lane(2, 20, 40, 0, successors=[3], predecessors=[1], left_neighbor=12),
        straight_lane(3, 40, 60, 0, successors=[999], predecessors=[2], left_neighbor=13),
        straight_lane(11, 0, 20, W, successors=[12], right_neighbor=1),
        straight_lane(12, 20, 40, W, successors=[13], right_neighbor=2),
        straight_lane(13, 40, 60, W, right_neighbor=3),
        straight_lane(21, 60, 0, -W),
    ]
    parking = np.array([[-10.0, 40], [10, 40], [10, 60], [-10, 60]])
    return Map(lanes={lane.id: lane for lane in lanes}, drivable_areas=[parking])


def test_reach_rule():
    f = DrivableRegionFinder(highway())
    assert f.reach(0.0) == pytest.approx(max(0.5 * 2 * 16, 20) + 5)
    assert f.reach(10.0) == pytest.approx(10 * 4 + 0.5 * 2 * 16 + 5)


def test_start_lane_found_and_heading_checked():
    f = DrivableRegionFinder(highway())
    starts, status = f.start_lanes(np.array([5.0, 0.3]), 0.1)
    assert status == "lane_graph" and set(starts) == {0} and starts[0] == pytest.approx(5.0)
    assert f.lane_ids[0] == 1
    # Opposite heading: lane 1 is rejected; the nearest aligned lane (21, 1.75 m away) is used.
    starts, status = f.start_lanes(np.array([5.0, 0.0]), math.pi)
    assert status == "nearest_lane" and [f.lane_ids[i] for i in starts] == [21]
    # Perpendicular: nothing aligned within 3 m.
    assert f.start_lanes(np.array([5.0, 0.0]), math.pi / 2) == ({}, "empty")


def test_walk_follows_successors_and_neighbours_and_stops_by_length():
    f = DrivableRegionFinder(highway())
    lanes, status = f.reachable_lanes(np.array([5.0, 0.0]), 0.0, speed=0.0)  # reach 25 m
    assert status == "lane_graph"
    assert lanes == pytest.approx({1: -5.0, 2: 15.0, 11: -5.0, 12: 15.0})
    lanes, _ = f.reachable_lanes(np.array([5.0, 0.0]), 0.0, speed=10.0)  # reach 61 m
    assert lanes == pytest.approx({1: -5.0, 2: 15.0, 3: 35.0, 11: -5.0, 12: 15.0, 13: 35.0})


def test_dead_end_and_missing_successor():
    f = DrivableRegionFinder(highway())
    region, status = f.region(np.array([5.0, 0.0]), 0.0, speed=40.0)  # reach far beyond lane 3's end
    assert status == "lane_graph"
    xmin, ymin, xmax, ymax = region.bounds
    assert (xmin, xmax) == pytest.approx((0.0, 60.0))
    assert (ymin, ymax) == pytest.approx((-W / 2, 1.5 * W))
    assert region.area == pytest.approx(60 * 2 * W)


def test_no_lane_falls_back_to_drivable_area_then_empty():
    f = DrivableRegionFinder(highway())
    region, status = f.region(np.array([0.0, 50.0]), 0.0, speed=0.0)
    assert status == "drivable_area"
    assert region.contains(shapely.Point(0, 50)) and region.area == pytest.approx(400.0, rel=1e-6)
    # Far from everything: empty.
    region, status = f.region(np.array([500.0, 500.0]), 0.0, speed=0.0)
    assert status == "empty" and region.is_empty
    # A drivable area only partly within reach is clipped to the reach disc.
    region, status = f.region(np.array([0.0, 75.0]), 0.0, speed=0.0)
    assert status == "drivable_area"
    assert shapely.Point(0, 75).buffer(f.reach(0.0) + 1e-6).contains(region)


def test_empty_map():
    f = DrivableRegionFinder(Map())
    region, status = f.region(np.zeros(2), 0.0, 5.0)
    assert status == "empty" and region.is_empty
    assert np.isposinf(signed_distance_field(region, RasterGeometry(8, 6, 1.0, (2, 3)))).all()


def test_invalid_lane_polygon_is_repaired():
    cl = np.array([[0.0, 0], [10, 0], [20, 0]])
    # Boundaries swap sides halfway: the outline is a self-intersecting bow tie.
    bow = LaneSegment(7, cl, np.array([[0.0, 2], [10, 0], [20, -2]]), np.array([[0.0, -2], [10, 0], [20, 2]]))
    assert not shapely.Polygon(bow.polygon()).is_valid
    f = DrivableRegionFinder(Map(lanes={7: bow}))
    region, status = f.region(np.array([5.0, 0.5]), 0.0, 0.0)
    assert status == "lane_graph" and region.is_valid
    assert region.area == pytest.approx(40.0)  # two triangles of 10 x 4 / 2


def test_region_in_actor_frame():
    lane = LaneSegment(
        1,
        np.array([[100.0, 50], [100, 90]]),
        np.array([[98.0, 50], [98, 90]]),
        np.array([[102.0, 50], [102, 90]]),
    )
    f = DrivableRegionFinder(Map(lanes={1: lane}))
    region, status = f.region(np.array([100.0, 60.0]), math.pi / 2, 0.0)  # heading north, on the lane
    assert status == "lane_graph"
    local = to_actor_frame(region, np.array([100.0, 60.0]), math.pi / 2)
    assert local.contains(shapely.Point(20.0, 0.0))  # 20 m ahead
    assert local.bounds == pytest.approx((-10.0, -2.0, 30.0, 2.0))


def test_other_lane_types_are_not_driven():
    m = highway()
    bike = straight_lane(31, 0, 60, -W, lane_type="BIKE")
    m.lanes[31] = bike
    m.lanes[1].right_neighbor = 31
    f = DrivableRegionFinder(m)
    lanes, _ = f.reachable_lanes(np.array([5.0, 0.0]), 0.0, speed=0.0)
    assert 31 not in lanes
    assert f.start_lanes(np.array([5.0, -W]), 0.0)[1] != "lane_graph"  # on the bike lane only


# ---------------------------------------------------------------------- neighbour direction
def test_opposite_direction_neighbour_is_not_entered():
    # As in Argoverse 2 maps: lane 1's right neighbour is the oncoming lane 21, which continues
    # (in its own direction, i.e. behind the actor) into lane 22.
    m = highway()
    m.lanes[1].right_neighbor = 21
    m.lanes[21].left_neighbor = 1
    m.lanes[21].successors = [22]
    m.lanes[22] = straight_lane(22, 0, -20, -W)
    f = DrivableRegionFinder(m)
    lanes, status = f.reachable_lanes(np.array([5.0, 0.0]), 0.0, speed=0.0)
    assert status == "lane_graph"
    assert lanes == pytest.approx({1: -5.0, 2: 15.0, 11: -5.0, 12: 15.0})  # the same-direction 11 is in
    region, _ = f.region(np.array([5.0, 0.0]), 0.0, speed=0.0)
    assert region.bounds[1] == pytest.approx(-W / 2)  # nothing of the oncoming carriageway
    # And from the oncoming lane, lane 1 is not entered either.
    lanes, status = f.reachable_lanes(np.array([15.0, -W]), math.pi, speed=0.0)
    assert status == "lane_graph" and lanes == pytest.approx({21: -45.0, 22: 15.0})


def slanted_lane(lane_id: int, start: tuple[float, float], angle: float, length: float = 20.0) -> LaneSegment:
    """A straight lane from ``start`` driving at ``angle`` (rad), 5 points."""
    u = np.array([math.cos(angle), math.sin(angle)])
    n = np.array([-u[1], u[0]])  # left of the driving direction
    cl = np.asarray(start) + np.linspace(0, length, 5)[:, None] * u
    return LaneSegment(lane_id, cl, cl + n * W / 2, cl - n * W / 2)


@pytest.mark.parametrize(
    ("angle_deg", "tolerance_deg", "entered"),
    [(30, 45, True), (-40, 45, True), (60, 45, False), (60, 90, True), (150, 90, False), (180, 180, True)],
)
def test_neighbour_direction_tolerance(angle_deg, tolerance_deg, entered):
    # Lane 1 drives along +x; its left neighbour 5 (10 m long) crosses the point beside lane 1's
    # midpoint at angle_deg, clear of the actor.
    angle = math.radians(angle_deg)
    mid = np.array([10.0, W])
    nb = slanted_lane(5, tuple(mid - 5.0 * np.array([math.cos(angle), math.sin(angle)])), angle, length=10.0)
    m = Map(lanes={1: straight_lane(1, 0, 20, 0, left_neighbor=5), 5: nb})
    f = DrivableRegionFinder(m, heading_tolerance=math.radians(tolerance_deg))
    starts, status = f.start_lanes(np.array([2.0, 0.0]), 0.0)
    assert status == "lane_graph" and [f.lane_ids[i] for i in starts] == [1]
    lanes, _ = f.reachable_lanes(np.array([2.0, 0.0]), 0.0, speed=0.0)
    assert (5 in lanes) == entered


def _tangent(lane: LaneSegment, xy: np.ndarray) -> np.ndarray:
    """Unit driving direction of ``lane``'s centerline near its point closest to ``xy`` (shapely reference)."""
    line = shapely.LineString(lane.centerline)
    s = line.project(shapely.Point(xy))
    a, b = (np.asarray(line.interpolate(v).coords[0]) for v in (max(s - 0.5, 0.0), min(s + 0.5, line.length)))
    return (b - a) / np.linalg.norm(b - a)


def test_real_map_regions_keep_to_the_actors_direction(av2_sample):
    """On the Argoverse 2 sample, no oncoming lane beside a vehicle enters its region.

    Reference: a naive closure over successors and neighbours where a neighbour counts only if
    its chord (end - start) does not point against its lane's chord; every visited lane must be in
    it. Lanes alongside the actor (path length < 0: start lanes and their neighbours) must drive
    within 90 deg of the actor's heading at the actor. (Lanes further on may legitimately turn
    away, e.g. after a left turn, so they are only covered by the closure.)
    """
    from scgan_zoo.sources.argoverse2 import find_scenarios, load_scenario

    rejected_links = 0
    checked = 0
    for path in find_scenarios(av2_sample):
        scene = load_scenario(path)
        f = DrivableRegionFinder(scene.map)
        drivable_ids = set(f.lane_ids)
        chord = {i: lane.centerline[-1] - lane.centerline[0] for i, lane in scene.map.lanes.items()}
        tr = scene.tracks
        t = tr.num_steps // 2
        for n in range(tr.num_actors):
            if tr.object_types[n] not in ("vehicle", "bus") or not tr.valid[n, t]:
                continue
            x, y, v, _, heading, _ = tr.states[n, t]
            xy = np.array([x, y])
            starts, status = f.start_lanes(xy, heading)
            if status != "lane_graph":
                continue
            lanes, _ = f.reachable_lanes(xy, heading, v)
            # The naive closure.
            todo = [f.lane_ids[i] for i in starts]
            closure = set(todo)
            while todo:
                lane = scene.map.lanes[todo.pop()]
                steps = list(lane.successors)
                for nb in (lane.left_neighbor, lane.right_neighbor):
                    if nb is None or nb not in drivable_ids:
                        continue
                    if float(chord[lane.id] @ chord[nb]) > 0:
                        steps.append(nb)
                    elif lane.id in lanes:
                        rejected_links += 1
                for j in steps:
                    if j in drivable_ids and j not in closure:
                        closure.add(j)
                        todo.append(j)
            assert set(lanes) <= closure, (path.name, tr.ids[n])
            u = np.array([math.cos(heading), math.sin(heading)])
            for lane_id, d0 in lanes.items():
                if d0 < 0:
                    assert float(_tangent(scene.map.lanes[lane_id], xy) @ u) > 0, (
                        path.name,
                        tr.ids[n],
                        lane_id,
                    )
            checked += 1
    assert checked >= 20
    assert rejected_links >= 5  # the sample really has oncoming neighbours next to visited lanes


def test_synthetic_neighbours_are_all_entered():
    # The synthetic world links only same-direction neighbours: the direction check keeps them all.
    from scgan_zoo.sources.synthetic import generate_scene

    links = 0
    for seed in (0, 1):
        m = generate_scene(seed).map
        f = DrivableRegionFinder(m, lane_types=tuple({lane.lane_type for lane in m.lanes.values()}))
        for lane in m.lanes.values():
            nbs = [n for n in (lane.left_neighbor, lane.right_neighbor) if n is not None and n in m.lanes]
            if not nbs:
                continue
            c = lane.centerline
            k = len(c) // 2 - 1  # on the lane, away from its ends (overlapping connectors)
            xy = 0.5 * (c[k] + c[k + 1])
            d = c[k + 1] - c[k]
            lanes, status = f.reachable_lanes(xy, math.atan2(d[1], d[0]), speed=0.0)
            assert status == "lane_graph" and set(nbs) <= set(lanes), (seed, lane.id)
            links += len(nbs)
    assert links >= 20


def test_region_crossing_the_raster_edge_is_not_clipped():
    # A fast actor (20 m/s) on a 200 m lane: reach = max(4 * 20 + 16, 20) + 5 = 101 m, beyond the
    # paper raster's ~50 m ahead. The region keeps going; the distance field (100 m ahead) sees it.
    lanes = [straight_lane(1, 0, 100, 0, successors=[2]), straight_lane(2, 100, 200, 0, predecessors=[1])]
    f = DrivableRegionFinder(Map(lanes={lane.id: lane for lane in lanes}))
    region, status = f.region(np.array([5.0, 0.0]), 0.0, 20.0)
    local = to_actor_frame(region, np.array([5.0, 0.0]), 0.0)
    raster = RasterGeometry()  # paper raster: ~50 m ahead
    assert status == "lane_graph" and local.bounds[2] > raster.extent["ahead"] + 40
    field = RasterGeometry(300, 200, 0.5, (100, 100))
    dist = signed_distance_field(local, field)
    row, col = (int(round(v)) for v in field.to_pixel(np.array([80.0, 0.0])))  # 80 m ahead, off-raster
    assert dist[row, col] == pytest.approx(-W / 2, abs=0.01)
    row, col = (int(round(v)) for v in field.to_pixel(np.array([80.0, 10.0])))
    assert dist[row, col] == pytest.approx(10.0 - W / 2, abs=0.01)


def test_lane_unions_are_cached_and_the_cache_is_bounded(monkeypatch):
    import scgan_zoo.render.drivable as drivable

    f = DrivableRegionFinder(highway())
    first, _ = f.region(np.array([5.0, 0.0]), 0.0, 10.0)
    again, _ = f.region(np.array([6.0, 0.0]), 0.0, 10.0)  # same lanes reached
    assert again is first and len(f._unions) == 1
    monkeypatch.setattr(drivable, "_UNION_CACHE", 2)
    for x in (25.0, 45.0, 55.0):
        f.region(np.array([x, 0.0]), 0.0, 1.0)
    assert len(f._unions) <= 2
