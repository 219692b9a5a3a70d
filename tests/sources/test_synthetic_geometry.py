"""Tests of the synthetic world's road-geometry options: angled arms (``arm_angle_jitter``) and bent arms
(``curved_arm_probability``, ``arm_curvature``, ``arm_bend_offset``): each does what it says, the lane graph, the
drivable areas and the crosswalks stay consistent, the traffic stays on the road, and off they draw nothing."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import shapely
import torch
from shapely.geometry import LineString, Polygon

from scgan_zoo.data.samples import SampleBuilder, eligible_targets
from scgan_zoo.data.statistics import lane_curvatures
from scgan_zoo.geometry import HEADING, RasterGeometry, wrap_angle
from scgan_zoo.metrics.functional.regions import exact_offroad_distance
from scgan_zoo.scene import VEHICLE_TYPES
from scgan_zoo.schema import SampleConfig
from scgan_zoo.sources.synthetic import (
    WORLD_V2_OPTIONS,
    SyntheticWorldConfig,
    compliance_stats,
    generate_world,
)
from scgan_zoo.sources.synthetic.layout import build_layout

JITTER = 15.0
GEOMETRY = SyntheticWorldConfig(arm_angle_jitter=JITTER, curved_arm_probability=0.8, arm_curvature=(0.01, 0.03))
NOISE_FREE = dict(position_noise=0.0, heading_noise=0.0, speed_noise=0.0, accel_noise=0.0, heading_rate_noise=0.0,
                  pedestrian_position_noise=0.0, pedestrian_heading_noise=0.0)
SEEDS = range(8)


@pytest.fixture(scope="module")
def worlds():
    return [generate_world(s, GEOMETRY) for s in SEEDS]


@pytest.fixture(scope="module")
def layouts():
    return [build_layout(np.random.default_rng(s), GEOMETRY) for s in range(30)]


def _heading(v: np.ndarray) -> float:
    return math.atan2(v[1], v[0])


def _circumcurvature(p: np.ndarray) -> np.ndarray:
    """Signed curvature (1/m) of the circle through each three consecutive points of ``p`` [N, 2]."""
    a, b, c = p[:-2], p[1:-1], p[2:]
    ab, bc, ca = b - a, c - b, a - c
    cross = ab[:, 0] * bc[:, 1] - ab[:, 1] * bc[:, 0]
    return 2 * cross / (np.linalg.norm(ab, axis=1) * np.linalg.norm(bc, axis=1) * np.linalg.norm(ca, axis=1))


# ------------------------------------------------------------------------------------------ off by default
def test_options_off_draw_nothing():
    # The geometry options' other knobs do not matter while the options are off: the same world, bit for bit
    # (nothing is drawn for them), and the default layout's arms are straight, at multiples of 90 degrees.
    off = SyntheticWorldConfig(**WORLD_V2_OPTIONS)
    knobs = replace(off, arm_curvature=(0.02, 0.03), arm_bend_offset=(10.0, 12.0))
    for seed in range(3):
        a, b = generate_world(seed, off), generate_world(seed, knobs)
        assert np.array_equal(a.scene.tracks.states, b.scene.tracks.states)
        assert [p.tobytes() for p in a.scene.map.drivable_areas] == [p.tobytes() for p in b.scene.map.drivable_areas]
        layout = build_layout(np.random.default_rng(seed), off)
        for arm in layout.arms.values():
            assert arm.kappa == 0.0 and arm.start == layout.half
            nominal = arm.k * math.pi / 2
            np.testing.assert_allclose(arm.u, [math.cos(nominal), math.sin(nominal)], atol=1e-15)
        assert len(layout.drivable[0]) == 4  # the square box


def test_the_options_keep_the_lanes_turns_and_signs_drawn_before_them(layouts):
    # Drawn last: a seed has the same lane counts, turn lanes, stop signs and crosswalks with the options on.
    for seed, on in enumerate(layouts[:10]):
        off = build_layout(np.random.default_rng(seed), replace(GEOMETRY, arm_angle_jitter=0.0, curved_arm_probability=0.0))
        assert on.kind == off.kind and on.arms.keys() == off.arms.keys() and on.width == off.width
        for k, arm in on.arms.items():
            ref = off.arms[k]
            assert (arm.n_in, arm.n_out, arm.allowed, arm.stop_sign, arm.crosswalk, arm.length) == \
                   (ref.n_in, ref.n_out, ref.allowed, ref.stop_sign, ref.crosswalk, ref.length)
        assert on.lane_maneuvers == off.lane_maneuvers and on.connector_turns == off.connector_turns


# ------------------------------------------------------------------------------------------ each option
def test_arm_angles_lie_within_the_jitter_in_order(layouts):
    offsets = []
    for layout in layouts:
        angles = []
        for k, arm in sorted(layout.arms.items()):
            # measured on the lanes: the exit lanes' first segment leaves the box along the arm
            first = layout.lanes[arm.out_chain[0][0]].centerline
            angle = _heading(first[1] - first[0])
            assert abs(wrap_angle(angle - _heading(arm.u))) < 1e-9
            offset = wrap_angle(angle - k * math.pi / 2)
            offsets.append(math.degrees(offset))
            angles.append(k * math.pi / 2 + offset)
        assert angles == sorted(angles)  # still counter-clockwise in arm order
        assert min(np.diff(angles + [angles[0] + 2 * math.pi])) > math.radians(90 - 2 * JITTER) - 1e-9
    offsets = np.abs(offsets)
    assert offsets.max() <= JITTER
    assert np.mean(offsets > 1.0) > 0.8 and offsets.max() > 0.7 * JITTER  # really off the multiples of 90


def test_bent_arms_have_the_configured_curvature(layouts):
    lo, hi = GEOMETRY.arm_curvature
    bent = arms = in_range = 0
    for layout in layouts:
        for arm in layout.arms.values():
            arms += 1
            if arm.kappa == 0.0:
                continue
            bent += 1
            # halved (up to 4 times) only where the bend would run into another road
            assert any(lo - 1e-12 <= abs(arm.kappa) * 2**h <= hi + 1e-12 for h in range(5))
            in_range += lo <= abs(arm.kappa)
            lo_off, hi_off = GEOMETRY.arm_bend_offset
            assert lo_off <= arm.bend - arm.start <= hi_off
            assert arm.bend_length <= math.radians(60.0) / abs(arm.kappa) + 1e-9
            for j, chain in enumerate(arm.out_chain):  # the lanes follow the bend, concentric with its centre line
                lat = -(j + 0.5) * layout.width
                line = np.concatenate([layout.lanes[chain[0]].centerline]
                                      + [layout.lanes[lid].centerline[1:] for lid in chain[1:]])
                s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(line, axis=0), axis=1))])
                s_ref = _reference_s(arm, s, lat)
                k = _circumcurvature(line)
                mid = s_ref[1:-1]
                on_bend = (mid > arm.bend + 1.5) & (mid < arm.bend + arm.bend_length - 1.5)
                straight = (mid < arm.bend - 1.5) | (mid > arm.bend + arm.bend_length + 1.5)
                assert on_bend.sum() >= 3
                np.testing.assert_allclose(k[on_bend], arm.kappa / (1 - arm.kappa * lat), rtol=1e-6)
                assert np.abs(k[straight]).max(initial=0.0) < 1e-9
                # the whole chain turns by the bend's angle (at most 60 degrees)
                total = wrap_angle(_heading(line[-1] - line[-2]) - _heading(line[1] - line[0]))
                assert total == pytest.approx(arm.kappa * arm.bend_length, abs=0.03)
    assert 0.6 < bent / arms < 0.95  # curved_arm_probability 0.8
    assert in_range >= 0.8 * bent


def _reference_s(arm, s: np.ndarray, lat: float) -> np.ndarray:
    """Arm coordinate of the points at arc length ``s`` along an outgoing lane at ``lat`` from the mouth: on the bend
    a lane at ``lat`` runs (1 - kappa lat) metres per metre of the centre line."""
    scale = 1 - arm.kappa * lat
    before = arm.bend - arm.start
    on = np.clip(s - before, 0.0, arm.bend_length * scale)
    return arm.start + np.minimum(s, before) + on / scale + np.maximum(s - before - arm.bend_length * scale, 0.0)


def test_the_road_curvature_statistic_moves_with_the_option():
    # `scgan_zoo.data.statistics.lane_curvatures`, the benchmark's road-curvature statistic: no curved lanes with the
    # option off (the defaults' other options on: angled arms stay straight), most of them on bends with it.
    off = replace(SyntheticWorldConfig(), curved_arm_probability=0.0)
    default = np.concatenate([lane_curvatures(generate_world(s, off).scene.map) for s in range(4)])
    cfg = SyntheticWorldConfig(curved_arm_probability=1.0, arm_curvature=(0.015, 0.02), arm_bend_offset=(5.0, 5.0))
    curved = np.concatenate([lane_curvatures(generate_world(s, cfg).scene.map) for s in range(4)])
    assert default.max() < 1e-9
    assert np.mean(curved > 0.01) > 0.3 and curved.max() <= 0.02 / (1 - 0.02 * 3 * 3.8) + 1e-6


# ------------------------------------------------------------------------------------------ consistency
def test_the_lane_graph_stays_consistent(worlds):
    n_neighbours = n_joints = 0
    for w in worlds:
        lanes = w.scene.map.lanes
        for lid, lane in lanes.items():
            c = lane.centerline
            for s in lane.successors:  # successors start where the lane ends, heading on
                nxt = lanes[s].centerline
                np.testing.assert_allclose(nxt[0], c[-1], atol=1e-9)
                if lane.is_intersection or lanes[s].is_intersection:
                    continue  # (connectors: below, from their Bezier's control points)
                # along an arm: the chords across the joint turn no more than those beside it (on a bend as much)
                jump = abs(wrap_angle(_heading(nxt[1] - nxt[0]) - _heading(c[-1] - c[-2])))
                beside = [abs(wrap_angle(_heading(p[2] - p[1]) - _heading(p[1] - p[0])))
                          for p in (c[-3:], nxt[:3]) if len(p) == 3]
                assert jump <= max(beside, default=0.0) + 1e-6, (lid, s, jump, beside)
                assert lid in lanes[s].predecessors
                n_joints += 1
            if lane.is_intersection:
                # a cubic Bezier sampled at equal steps of its parameter: its control points, fitted, give its end
                # tangents, which run on from the approach lane's last chord and into the exit lane's first one
                ctrl = _bezier_controls(c)
                approach, exit_lane = lanes[lane.predecessors[0]].centerline, lanes[lane.successors[0]].centerline
                for tangent, chord in ((ctrl[1] - ctrl[0], approach[-1] - approach[-2]),
                                       (ctrl[3] - ctrl[2], exit_lane[1] - exit_lane[0])):
                    assert abs(wrap_angle(_heading(tangent) - _heading(chord))) < 1e-6, lid
                n_joints += 2
            # boundaries half a lane width to the left and right when driving along
            t = np.gradient(c, axis=0)
            left, right = lane.left_boundary - c, lane.right_boundary - c
            assert np.all(t[:, 0] * left[:, 1] - t[:, 1] * left[:, 0] > 0)
            assert np.all(t[:, 0] * right[:, 1] - t[:, 1] * right[:, 0] < 0)
            np.testing.assert_allclose(np.linalg.norm(left, axis=1), np.linalg.norm(right, axis=1), rtol=1e-9)
            assert np.all(np.abs(np.linalg.norm(left, axis=1) - 0.5 * _width(w)) < 1e-6)
            for nb_id in (lane.left_neighbor, lane.right_neighbor):
                if nb_id is None:
                    continue
                nb = lanes[nb_id]
                # parallel: every point one lane width from the neighbour, pointing the same way
                d = shapely.distance(shapely.points(c), LineString(nb.centerline))
                np.testing.assert_allclose(d, _width(w), atol=0.01)
                assert np.dot(c[-1] - c[0], nb.centerline[-1] - nb.centerline[0]) > 0
                n_neighbours += 1
    assert n_neighbours > 50 and n_joints > 200


def _bezier_controls(points: np.ndarray) -> np.ndarray:
    """``[4, 2]`` control points of the cubic Bezier sampled at equal parameter steps as ``points`` [N, 2] (least
    squares, asserting an exact fit)."""
    t = np.linspace(0.0, 1.0, len(points))[:, None]
    basis = np.concatenate([(1 - t) ** 3, 3 * (1 - t) ** 2 * t, 3 * (1 - t) * t**2, t**3], axis=1)
    ctrl, *_ = np.linalg.lstsq(basis, points, rcond=None)
    np.testing.assert_allclose(basis @ ctrl, points, atol=1e-8)
    return ctrl


def _width(w) -> float:
    lane = next(iter(w.scene.map.lanes.values()))
    return float(np.linalg.norm(lane.left_boundary[0] - lane.right_boundary[0]))


def test_turn_classes_match_the_geometry_of_angled_arms(worlds):
    kinds = set()
    for w in worlds:
        lanes = w.scene.map.lanes
        for cid, turn in w.connector_turns.items():
            approach, exit_lane = lanes[lanes[cid].predecessors[0]], lanes[lanes[cid].successors[0]]
            d0 = approach.centerline[-1] - approach.centerline[-2]
            d1 = exit_lane.centerline[1] - exit_lane.centerline[0]
            dh = math.degrees(wrap_angle(_heading(d1) - _heading(d0)))
            # arms within 15 degrees of 90-degree multiples: straights within 30 degrees, turns 60-120
            expected = {"left": (60, 120), "straight": (-30, 30), "right": (-120, -60)}[turn]
            assert expected[0] - 1e-6 <= dh <= expected[1] + 1e-6, (cid, turn, dh)
            kinds.add(turn)
    assert kinds == {"left", "straight", "right"}


def test_drivable_areas_cover_the_lanes_and_clear_each_other(worlds, layouts):
    for w in worlds:
        m = w.scene.map
        polys = [Polygon(p) for p in m.drivable_areas]
        assert all(p.is_valid for p in polys)
        area = shapely.union_all(polys)
        near = area.buffer(1e-6)
        for lane in m.lanes.values():
            assert near.covers(LineString(lane.centerline)), lane.id  # every centreline point on the road
            if not lane.is_intersection:
                assert area.buffer(1e-3).covers(Polygon(lane.polygon())), lane.id
        for cw in m.crosswalks:
            assert Polygon(cw).area > 5.0 and near.covers(Polygon(cw))
    for layout in layouts:
        roads = [Polygon(p) for p in layout.drivable[1:]]
        for i, a in enumerate(roads):  # the roads meet in the box only: pairwise apart by the corner margin
            for b in roads[i + 1 :]:
                assert a.distance(b) > 2.0
        box = Polygon(layout.drivable[0])
        assert box.is_valid
        connectors = shapely.union_all([shapely.make_valid(Polygon(ln.polygon())) for ln in layout.lanes.values()
                                        if ln.is_intersection])
        for arm, road in zip(layout.arms.values(), roads, strict=True):
            # each road overlaps the box by its 0.5 m strip at the mouth; beyond it the box reaches only where a
            # connector lane does (its outline's ends, offset along one-sided normals, stick out a little)
            lat = (-arm.n_out * layout.width, arm.n_in * layout.width)
            beyond = Polygon(arm.outline(arm.start + 0.01, arm.end, *lat))
            assert box.intersection(beyond).difference(connectors).area < 1e-6
            assert box.intersection(Polygon(arm.outline(arm.start + 1.0, arm.end, *lat))).area < 1e-6
            assert road.intersection(box).area > 0.4 * layout.width


def test_crosswalks_cross_their_arm_before_any_bend(layouts):
    n = 0
    for layout in layouts:
        cws = iter(layout.crosswalks)
        for arm in layout.arms.values():
            if arm.crosswalk is None:
                continue
            cw = next(cws)
            assert arm.start < arm.start + arm.crosswalk[1] < arm.bend
            side = cw[1] - cw[0]  # along the arm, then across it
            assert abs(np.dot(side / np.linalg.norm(side), arm.u)) == pytest.approx(1.0)
            assert np.dot(cw[2] - cw[1], arm.u) == pytest.approx(0.0, abs=1e-9)
            n += 1
    assert n > 20


# ------------------------------------------------------------------------------------------ traffic
def test_traffic_stays_on_the_road_and_turns_as_its_lanes_say():
    cfg = replace(GEOMETRY, **NOISE_FREE)
    checked = 0
    for seed in range(6):
        w = generate_world(seed, cfg)
        scene, lanes = w.scene, w.scene.map.lanes
        region = shapely.union_all([Polygon(ln.polygon()).buffer(0) for ln in lanes.values()]).buffer(0.5)
        shapely.prepare(region)
        tr = scene.tracks
        for i, typ in enumerate(tr.object_types):
            if typ not in VEHICLE_TYPES + ("cyclist",):
                continue
            xy = tr.states[i, tr.valid[i], :2]
            assert shapely.contains_xy(region, xy[:, 0], xy[:, 1]).all(), (seed, tr.ids[i])
            path = w.lane_paths[tr.ids[i]]
            conn = [lid for lid in path if lid in w.connector_turns]
            if typ in VEHICLE_TYPES and conn and 0 < path.index(conn[0]) < len(path) - 1:
                # across its connector, the vehicle turns by the connector's class
                on = np.isin(_lane_of(w, i), conn)
                h = tr.states[i, tr.valid[i], HEADING]
                k = np.flatnonzero(on)
                dh = math.degrees(wrap_angle(h[min(k[-1] + 1, len(h) - 1)] - h[max(k[0] - 1, 0)]))
                observed = "left" if dh > 45 else "right" if dh < -45 else "straight"
                assert observed == w.connector_turns[conn[0]], (seed, tr.ids[i], dh)
                checked += 1
    assert checked > 20


def _lane_of(w, i: int) -> np.ndarray:
    """The lane id under each observed position of track ``i`` (nearest centreline among its lane path)."""
    tr, lanes = w.scene.tracks, w.scene.map.lanes
    path = w.lane_paths[tr.ids[i]]
    xy = shapely.points(tr.states[i, tr.valid[i], :2])
    d = np.stack([shapely.distance(LineString(lanes[lid].centerline), xy) for lid in path])
    return np.asarray(path)[np.argmin(d, axis=0)]


def test_the_papers_compliance_case_still_occurs(worlds):
    stats = compliance_stats([w.scene for w in worlds])
    assert stats["eligible"] > 500
    assert stats["rate"] >= 0.10, stats


def test_samples_drivable_regions_hold_their_ground_truth(worlds):
    # What ORD / ORFP measure against: the sample's drivable region (the lane-graph walk of `render.drivable`)
    # holds the logged future of a vehicle on an angled or bent road, up to the tracker noise.
    config = SampleConfig(raster=RasterGeometry(40, 40, 1.0, (10, 20)),
                          drivable_field=RasterGeometry(30, 20, 3.0, (10, 10)))
    offs, statuses = [], []
    for w in worlds[:3]:
        builder = SampleBuilder(w.scene, config)
        for actor, t in eligible_targets(w.scene, config, time_stride=15)[:25]:
            s = builder.build(actor, t)
            d, _ = exact_offroad_distance(torch.from_numpy(s["future"][None].astype(np.float64)), [s["drivable"]])
            offs.append(float(d.max()))
            statuses.append(s["meta"]["drivable_status"])
    assert len(offs) >= 50 and statuses.count("lane_graph") >= 0.95 * len(statuses)
    assert max(offs) < 0.5


def test_pedestrians_on_bent_sidewalks_stay_off_the_road():
    cfg = SyntheticWorldConfig(curved_arm_probability=1.0, arm_curvature=(0.02, 0.03), crosswalk_probability=0.0,
                               num_pedestrians=(8, 8), **NOISE_FREE)
    walked = 0
    for seed in range(4):
        w = generate_world(seed, cfg)
        area = shapely.union_all([Polygon(p) for p in w.scene.map.drivable_areas])
        tr = w.scene.tracks
        for i, typ in enumerate(tr.object_types):
            if typ != "pedestrian":
                continue
            st = tr.states[i]
            assert shapely.distance(area, shapely.points(st[:, :2])).min() > 0.5, (seed, i)
            step = np.diff(st[:, :2], axis=0)
            moving = np.linalg.norm(step, axis=1) > 0.05
            if moving.sum() > 10:  # facing where it walks, bends included
                dh = wrap_angle(np.arctan2(step[moving, 1], step[moving, 0]) - st[1:][moving, HEADING])
                assert np.abs(dh).max() < 0.05
                walked += 1
    assert walked >= 5


# ------------------------------------------------------------------------------------------ config
@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"arm_angle_jitter": -1.0}, "arm_angle_jitter"),
        ({"arm_angle_jitter": 22.5}, "arm_angle_jitter"),
        ({"curved_arm_probability": 1.5}, "curved_arm_probability"),
        ({"arm_curvature": (0.02, 0.01)}, "arm_curvature"),
        ({"arm_curvature": (0.01, 0.05)}, "arm_curvature"),
        ({"arm_bend_offset": (9.0, 8.0)}, "arm_bend_offset"),
        ({"curved_arm_probability": 0.5, "arm_bend_offset": (3.0, 8.0)}, "arm_bend_offset"),
    ],
)
def test_config_rejects_bad_geometry(kwargs, field):
    with pytest.raises(ValueError, match=field):
        SyntheticWorldConfig(**kwargs)
