"""Tests of the procedural synthetic world: map geometry, lane graph, traffic, noise, determinism."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString, Polygon

from scgan_zoo.geometry import HEADING, HEADING_RATE, V, wrap_angle
from scgan_zoo.scene import DT, VEHICLE_TYPES, Scene
from scgan_zoo.sources.synthetic import (
    WORLD_V2_OPTIONS,
    SyntheticWorldConfig,
    classify_maneuver,
    compliance_stats,
    generate_scene,
    generate_world,
)

SEEDS = range(20)
NOISE_FREE = SyntheticWorldConfig(
    position_noise=0.0, heading_noise=0.0, speed_noise=0.0, accel_noise=0.0, heading_rate_noise=0.0,
    pedestrian_position_noise=0.0, pedestrian_heading_noise=0.0,
)


@pytest.fixture(scope="module")
def worlds():
    return [generate_world(s) for s in SEEDS]


@pytest.fixture(scope="module")
def clean_worlds():
    return [generate_world(s, NOISE_FREE) for s in range(8)]


def _direction(line: np.ndarray) -> np.ndarray:
    d = line[-1] - line[0]
    return d / np.linalg.norm(d)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _turn_from_geometry(centerline: np.ndarray) -> str:
    """Turn class of a connector from the heading change between its first and last segments."""
    d0, d1 = centerline[1] - centerline[0], centerline[-1] - centerline[-2]
    dh = math.degrees(wrap_angle(math.atan2(d1[1], d1[0]) - math.atan2(d0[1], d0[0])))
    return "left" if dh > 45 else "right" if dh < -45 else "straight"


# ------------------------------------------------------------------------------------------ scene model
def test_scene_identity_and_time_grid():
    scene = generate_scene(42)
    assert isinstance(scene, Scene)
    assert (scene.scene_id, scene.source, scene.city) == ("synth-000042", "synthetic", "synthetic")
    assert scene.tracks.num_steps == 110
    np.testing.assert_allclose(scene.timestamps, np.arange(110) * 0.1)
    assert set(scene.tracks.object_types) <= {"vehicle", "bus", "pedestrian", "cyclist"}
    assert scene.focal_track_id in scene.tracks.ids
    focal = scene.tracks.ids.index(scene.focal_track_id)
    assert scene.tracks.object_types[focal] in VEHICLE_TYPES and scene.tracks.categories[focal] == 3


def test_same_seed_is_bit_identical_and_seeds_differ():
    a, b, c = generate_world(7), generate_world(7), generate_world(8)
    ta, tb = a.scene.tracks, b.scene.tracks
    assert ta.ids == tb.ids and ta.object_types == tb.object_types
    for name in ("states", "valid", "sizes", "categories"):
        assert np.array_equal(getattr(ta, name), getattr(tb, name)), name
    assert a.scene.map.lanes.keys() == b.scene.map.lanes.keys()
    for lid, lane in a.scene.map.lanes.items():
        other = b.scene.map.lanes[lid]
        assert np.array_equal(lane.centerline, other.centerline) and lane.successors == other.successors
    assert a.lane_paths == b.lane_paths
    tc = c.scene.tracks
    assert ta.states.shape != tc.states.shape or not np.array_equal(ta.states, tc.states)
    assert not np.allclose(a.center, c.center)


# ------------------------------------------------------------------------------------------ lane graph
def test_lane_graph_is_symmetric_and_continuous(worlds):
    for w in worlds:
        lanes = w.scene.map.lanes
        for lid, lane in lanes.items():
            assert lane.id == lid
            for s in lane.successors:
                assert lid in lanes[s].predecessors
                np.testing.assert_allclose(lanes[s].centerline[0], lane.centerline[-1], atol=1e-9)
            for p in lane.predecessors:
                assert lid in lanes[p].successors
            if lane.is_intersection:
                # A connector joins one approach lane to one exit lane, both outside the intersection.
                assert len(lane.predecessors) == 1 and len(lane.successors) == 1
                assert not lanes[lane.predecessors[0]].is_intersection
                assert not lanes[lane.successors[0]].is_intersection
                assert lane.left_neighbor is None and lane.right_neighbor is None


def test_neighbours_point_the_same_way_on_the_correct_side(worlds):
    n_checked = 0
    for w in worlds:
        lanes = w.scene.map.lanes
        for lane in lanes.values():
            mid = lane.centerline.mean(axis=0)
            d = _direction(lane.centerline)
            for nb_id, side, back in ((lane.left_neighbor, 1.0, "right_neighbor"),
                                      (lane.right_neighbor, -1.0, "left_neighbor")):
                if nb_id is None:
                    continue
                nb = lanes[nb_id]
                assert getattr(nb, back) == lane.id
                assert float(np.dot(d, _direction(nb.centerline))) > 0.999
                offset = nb.centerline.mean(axis=0) - mid
                assert side * _cross(d, offset) > 0  # left neighbour on the left, right on the right
                assert 3.2 - 1e-6 <= abs(_cross(d, offset)) <= 3.8 + 1e-6  # one lane width apart
                n_checked += 1
    assert n_checked > 50


def test_boundaries_lie_left_and_right_when_driving_along(worlds):
    for w in worlds:
        for lane in w.scene.map.lanes.values():
            c = lane.centerline
            t = np.gradient(c, axis=0)
            left, right = lane.left_boundary - c, lane.right_boundary - c
            assert np.all(_cross(t, left) > 0) and np.all(_cross(t, right) < 0)
            half = np.linalg.norm(left, axis=1)
            assert np.all((half > 1.6 - 1e-9) & (half < 1.9 + 1e-9))
            np.testing.assert_allclose(np.linalg.norm(right, axis=1), half)


def test_drivable_areas_cover_lanes_and_crosswalks(worlds):
    n_crosswalks = 0
    for w in worlds:
        m = w.scene.map
        area = shapely.union_all([Polygon(p) for p in m.drivable_areas]).buffer(1e-6)
        for lane in m.lanes.values():
            assert area.covers(LineString(lane.centerline)), lane.id
        for cw in m.crosswalks:
            poly = Polygon(cw)
            assert poly.area > 5.0 and area.covers(poly)
            n_crosswalks += 1
    assert n_crosswalks > 0


def test_turn_only_lanes_are_encoded_in_the_lane_graph(worlds):
    patterns = set()
    for w in worlds:
        lanes = w.scene.map.lanes
        for lid, allowed in w.lane_maneuvers.items():
            lane = lanes[lid]
            ends_at_box = any(lanes[s].is_intersection for s in lane.successors)
            if not ends_at_box:
                assert len(lane.successors) == 1 and w.lane_maneuvers[lane.successors[0]] == allowed
                continue
            # The successors are exactly the connectors of the allowed manoeuvres, judged from geometry.
            assert all(lanes[s].is_intersection for s in lane.successors)
            turns = [_turn_from_geometry(lanes[s].centerline) for s in lane.successors]
            assert sorted(turns) == sorted(allowed)
            assert turns == [w.connector_turns[s] for s in lane.successors]
            patterns.add(frozenset(allowed))
    for needed in ({"left"}, {"right"}, {"straight"}, {"straight", "right"}):
        assert frozenset(needed) in patterns


def test_t_and_four_way_intersections_across_seeds(worlds):
    kinds = set()
    for w in worlds:
        lanes = w.scene.map.lanes
        # Count arms from the map alone: distinct exit directions of the connectors.
        exits = set()
        for lane in lanes.values():
            if lane.is_intersection:
                d = lane.centerline[-1] - lane.centerline[-2]
                exits.add(round(math.degrees(wrap_angle(math.atan2(d[1], d[0]) - w.rotation)) / 90.0) % 4)
        assert len(exits) == (3 if w.kind == "T" else 4)
        kinds.add(w.kind)
    assert kinds == {"T", "4-way"}


# ------------------------------------------------------------------------------------------ traffic
def _vehicle_rows(scene: Scene, types: tuple[str, ...] = VEHICLE_TYPES) -> list[int]:
    return [i for i, t in enumerate(scene.tracks.object_types) if t in types]


def test_every_actor_is_valid_on_one_contiguous_run(worlds):
    for w in worlds:
        tr = w.scene.tracks
        for i in range(tr.num_actors):
            steps = np.flatnonzero(tr.valid[i])
            assert steps.size > 0 and np.all(np.diff(steps) == 1), tr.ids[i]
            assert np.all(tr.states[i, ~tr.valid[i]] == 0.0)
    entering = sum(not w.scene.tracks.valid[i, 0] for w in worlds for i in _vehicle_rows(w.scene))
    leaving = sum(not w.scene.tracks.valid[i, -1] for w in worlds for i in _vehicle_rows(w.scene))
    assert entering > 0 and leaving > 0


def test_vehicles_and_cyclists_stay_in_lanes(worlds):
    for w in worlds:
        scene = w.scene
        lanes = shapely.union_all([Polygon(ln.polygon()).buffer(0) for ln in scene.map.lanes.values()])
        region = lanes.buffer(0.5)
        shapely.prepare(region)
        tr = scene.tracks
        for i in _vehicle_rows(scene, VEHICLE_TYPES + ("cyclist",)):
            xy = tr.states[i, tr.valid[i], :2]
            assert shapely.contains_xy(region, xy[:, 0], xy[:, 1]).all(), tr.ids[i]


def test_lane_paths_walk_the_graph_and_respect_turn_only_lanes(worlds):
    left_only_turns = 0
    for w in worlds:
        lanes = w.scene.map.lanes
        tr = w.scene.tracks
        for i in _vehicle_rows(w.scene):
            path = w.lane_paths[tr.ids[i]]
            assert path, tr.ids[i]
            changes = 0  # a lane change (``lane_change_probability``) steps once to a same-direction neighbour
            for a, b in zip(path, path[1:], strict=False):
                changes += b not in lanes[a].successors
                assert b in lanes[a].successors or b in (lanes[a].left_neighbor, lanes[a].right_neighbor)
            assert changes <= 1
            connectors = [lid for lid in path if lanes[lid].is_intersection]
            assert len(connectors) <= 1
            if not connectors:
                continue
            cid = connectors[0]
            approach = lanes[cid].predecessors[0]
            turn = w.connector_turns[cid]
            assert turn in w.lane_maneuvers[approach]
            if w.lane_maneuvers[approach] == frozenset({"left"}):
                assert turn == "left"
                left_only_turns += 1
            k = path.index(cid)
            if 0 < k < len(path) - 1:  # observed before and after the connector: check the real motion across it
                # (from where it is nearest the connector's start to its end: over the whole track a bent arm's bend,
                # up to 60 degrees, would count too; the jittered arms keep a straight within 20 degrees)
                xy, h = tr.states[i, tr.valid[i], :2], tr.states[i, tr.valid[i], HEADING]
                t0, t1 = (int(np.argmin(np.linalg.norm(xy - p, axis=1))) for p in lanes[cid].centerline[[0, -1]])
                dh = math.degrees(wrap_angle(h[t1] - h[t0]))
                observed = "left" if dh > 45 else "right" if dh < -45 else "straight"
                assert observed == turn, (tr.ids[i], dh, turn)
    assert left_only_turns > 0


def test_followers_keep_their_distance(clean_worlds):
    """Vehicles heading the same way (queues, merges) essentially never overlap; crossings are not modelled."""
    overlaps = close_followers = pair_steps = 0
    for w in clean_worlds:
        tr = w.scene.tracks
        rows = _vehicle_rows(w.scene)
        for k, a in enumerate(rows):
            for b in rows[k + 1 :]:
                both = tr.valid[a] & tr.valid[b]
                h = tr.states[a, both, HEADING]
                d = tr.states[b, both, :2] - tr.states[a, both, :2]
                along = np.abs(np.cos(h) * d[:, 0] + np.sin(h) * d[:, 1])  # in a's frame
                across = np.abs(-np.sin(h) * d[:, 0] + np.cos(h) * d[:, 1])
                same_way = np.abs(wrap_angle(tr.states[b, both, HEADING] - h)) < 0.5
                same_lane = same_way & (across < 0.5 * (tr.sizes[a, 1] + tr.sizes[b, 1]) - 0.2)
                bumpers = 0.5 * (tr.sizes[a, 0] + tr.sizes[b, 0])
                overlaps += int(np.sum(same_lane & (along < bumpers - 0.3)))
                close_followers += int(np.sum(same_lane & (along < bumpers + 6.0)))
                pair_steps += int(both.sum())
    assert close_followers > 100  # queues do form, so the check below is not vacuous
    assert overlaps <= 1e-4 * pair_steps


def test_stop_signs_hold_vehicles_for_their_dwell_and_then_release_them():
    """World version 2: every vehicle that comes to rest before its stop sign waits there for its dwell time and
    then goes (in world version 1 the wait was counted only within 2 m of the stop position, so most cars, at
    rest their minimum gap of 1.5-3 m short of it, waited for good)."""
    from scgan_zoo.sources.synthetic.world import simulated_traffic

    # the stop signs alone (version 2's world; the red lights of version 3 hold some of these arms as well)
    cfg = SyntheticWorldConfig(**WORLD_V2_OPTIONS, stop_sign_probability=1.0, num_steps=300)  # 30 s: queue, wait, go
    budget = int(15.0 / DT)  # ample for a queue's waits (each 1-2 s) and creeping up to the line
    waited = far = 0
    for seed in range(8):
        _, _, agents, sim = simulated_traffic(seed, cfg)
        for i, ag in enumerate(agents):
            if not math.isfinite(ag.stop_s):
                continue
            at_rest = sim.valid[i] & sim.stopping[i] & (sim.v[i] < 0.05) & (ag.stop_s - sim.s[i] < 4.0)
            if not at_rest.any():
                continue
            t0 = int(np.flatnonzero(at_rest)[0])
            if t0 + budget >= cfg.num_steps or not sim.valid[i, t0 : t0 + budget].all():
                continue
            waited += 1
            far += ag.min_gap > 2.0  # the cars version 1 never released
            released = np.flatnonzero(~sim.stopping[i, t0:])
            assert released.size and released[0] <= budget, (seed, i, ag.min_gap, ag.stop_dwell)
            after = t0 + int(released[0])
            slow_near = sim.valid[i, :after] & (sim.v[i, :after] < 0.3) & (ag.stop_s - sim.s[i, :after] < 4.0)
            assert slow_near.sum() * DT >= ag.stop_dwell - DT  # it did wait its dwell at the line
            assert sim.s[i, after:].max() > ag.stop_s  # and then crossed the line
    assert waited >= 15 and far >= 5, (waited, far)  # not vacuous


def test_red_lights_hold_their_arms_until_green_and_queue_the_traffic():
    from scgan_zoo.sources.synthetic.layout import build_layout
    from scgan_zoo.sources.synthetic.world import simulated_traffic

    on = SyntheticWorldConfig(red_light_probability=1.0, red_until=(9.0, 9.0))  # with the other options (defaults)
    off = replace(on, red_light_probability=0.0)
    for seed in range(4):  # drawn after the rest of the layout (angles and bends too): the same roads and lane graph
        off_layout = build_layout(np.random.default_rng(seed), off)
        on_layout = build_layout(np.random.default_rng(seed), on)
        assert off_layout.red_until == {} and on_layout.red_until == {k: 9.0 for k in on_layout.arms}
        assert off_layout.lanes.keys() == on_layout.lanes.keys()
        for k, lane in off_layout.lanes.items():
            assert np.array_equal(lane.centerline, on_layout.lanes[k].centerline)
            assert lane.successors == on_layout.lanes[k].successors
    # Nobody held crosses before green, with the other options or without; the red lights alone (version 2's world
    # otherwise: yielding left turners, at the defaults, stop traffic too) at least double the slow vehicles.
    alone = replace(SyntheticWorldConfig(**WORLD_V2_OPTIONS), red_light_probability=1.0, red_until=(9.0, 9.0))
    green = int(round(9.0 / DT))
    held = went = 0
    slow, queued = {"on": 0, "off": 0, "with the options": 0}, {"on": 0, "off": 0, "with the options": 0}
    for seed in range(10):
        for name, cfg in (("on", alone), ("off", replace(alone, red_light_probability=0.0)), ("with the options", on)):
            _, _, agents, sim = simulated_traffic(seed, replace(cfg, num_steps=160))
            t = green - 5  # just before green
            for i, ag in enumerate(agents):
                if ag.object_type == "cyclist" or not sim.valid[i, t]:
                    continue
                short = ag.route.stop_s - 0.5 * ag.length - 0.5 - sim.s[i, t]  # to where it would stop, m
                slow[name] += sim.v[i, t] < 0.5
                queued[name] += sim.v[i, t] < 0.5 and 3.0 < short < 80.0  # crawling behind another car
                if name == "off" or not math.isfinite(ag.stop_s):
                    continue
                before = sim.valid[i, :green]
                assert (sim.s[i, :green][before] <= ag.stop_s + 1e-9).all()  # nobody held crosses before green
                held += 1
                went += bool((sim.s[i, green:][sim.valid[i, green:]] > ag.stop_s).any())
    assert held >= 100 and went >= 50, (held, went)
    assert slow["on"] >= 2 * slow["off"] and queued["on"] > queued["off"], (slow, queued)
    rate = compliance_stats([generate_scene(s, alone) for s in range(6)])["rate"]
    assert rate > 0.05  # the paper's case still occurs (vehicles turning after the light)


def test_vehicles_slow_down_for_turns(clean_worlds):
    cfg = SyntheticWorldConfig()
    turning_speed, straight_speed, lateral = [], [], []
    for w in clean_worlds:
        tr = w.scene.tracks
        for i in _vehicle_rows(w.scene):
            st = tr.states[i, tr.valid[i]]
            lateral.append(np.abs(st[:, V] * st[:, HEADING_RATE]).max())  # v^2 * curvature
            conn = [lid for lid in w.lane_paths[tr.ids[i]] if lid in w.connector_turns]
            if conn and len(st) > 30:
                if w.connector_turns[conn[0]] == "straight":
                    straight_speed.append(st[:, V].min())
                else:
                    turning_speed.append(st[np.argmax(np.abs(st[:, HEADING_RATE])), V])
    assert np.median(turning_speed) < 0.6 * np.median(straight_speed)
    assert max(lateral) <= 1.6 * cfg.lateral_accel[1]


def test_pedestrians_and_cyclists_are_context_actors(worlds):
    n_ped = n_cyc = on_crosswalk = 0
    for w in worlds:
        tr = w.scene.tracks
        crosswalks = shapely.union_all([Polygon(p) for p in w.scene.map.crosswalks]) if w.scene.map.crosswalks else None
        for i, t in enumerate(tr.object_types):
            if t == "pedestrian":
                n_ped += 1
                assert tr.valid[i].all() and tr.categories[i] == 1
                assert np.all(tr.states[i, :, V] < 2.2)
                if crosswalks is not None:
                    xy = tr.states[i, :, :2]
                    on_crosswalk += bool(shapely.contains_xy(crosswalks, xy[:, 0], xy[:, 1]).any())
            elif t == "cyclist":
                n_cyc += 1
                assert tr.categories[i] == 1 and np.all(tr.states[i, tr.valid[i], V] < 7.0)
    assert n_ped > 20 and n_cyc > 5 and on_crosswalk > 5


def test_states_match_finite_differences(worlds, clean_worlds):
    for group, v_tol, h_tol in ((clean_worlds, 0.05, 0.01), (worlds, 0.35, 0.05)):
        speed_err, heading_err, rate_err = [], [], []
        for w in group:
            tr = w.scene.tracks
            for i in _vehicle_rows(w.scene):
                st = tr.states[i, tr.valid[i]]
                if len(st) < 5:
                    continue
                vel = (st[2:, :2] - st[:-2, :2]) / (2 * DT)  # central differences
                fd_speed = np.linalg.norm(vel, axis=1)
                speed_err.append(np.abs(fd_speed - st[1:-1, V]))
                moving = fd_speed > 3.0
                fd_heading = np.arctan2(vel[:, 1], vel[:, 0])
                heading_err.append(np.abs(wrap_angle(fd_heading - st[1:-1, HEADING]))[moving])
                fd_rate = wrap_angle(st[2:, HEADING] - st[:-2, HEADING]) / (2 * DT)
                rate_err.append(np.abs(fd_rate - st[1:-1, HEADING_RATE])[moving])
        speed_err, heading_err = np.concatenate(speed_err), np.concatenate(heading_err)
        assert np.median(speed_err) < v_tol and np.percentile(speed_err, 99) < 10 * v_tol + 0.2
        assert np.median(heading_err) < h_tol
        assert np.median(np.concatenate(rate_err)) < 0.1
    # The noisy tracks really carry noise (not the clean trajectories).
    noisy, clean = generate_scene(0), generate_scene(0, NOISE_FREE)
    diff = np.linalg.norm(noisy.tracks.states[..., :2] - clean.tracks.states[..., :2], axis=-1)[noisy.tracks.valid]
    assert 0.03 < np.median(diff) < 0.2


# ------------------------------------------------------------------------------------------ manoeuvres
def _arc(radius: float, speed: float, sign: float) -> np.ndarray:
    t = np.arange(1, 9) * 0.5
    th = speed * t / radius
    return np.stack([radius * np.sin(th), sign * radius * (1 - np.cos(th))], axis=1)


def test_classify_maneuver_on_analytic_paths():
    t = np.arange(1, 9) * 0.5
    assert classify_maneuver(np.stack([10 * t, 0 * t], axis=1)) == "straight"
    assert classify_maneuver(_arc(12.0, 5.0, +1.0)) == "left"
    assert classify_maneuver(_arc(12.0, 5.0, -1.0)) == "right"
    assert classify_maneuver(np.stack([0.2 * t, 0.01 * t], axis=1)) == "stationary"
    # A lane change (3.5 m over 40 m, smooth) is not a turn.
    x = 10 * t
    lane_change = np.stack([x, 3.5 * (1 - np.cos(np.pi * x / 40)) / 2], axis=1)
    assert classify_maneuver(lane_change) == "straight"
    # A gentle 200 m-radius curve is straight; the chord rule catches a sharp turn that ends straight.
    assert classify_maneuver(_arc(200.0, 10.0, 1.0)) == "straight"
    hook = np.array([[1, 0], [2, 0.5], [3, 2], [3.5, 4], [3.6, 6], [3.6, 8], [3.6, 10], [3.6, 12.0]])
    assert classify_maneuver(hook) == "left"
    with pytest.raises(ValueError, match="future_xy"):
        classify_maneuver(np.zeros((8, 3)))


def test_compliance_cases_are_frequent(worlds):
    stats = compliance_stats([w.scene for w in worlds])
    assert stats["eligible"] > 1000
    assert stats["compliance_cases"] <= stats["straight_history"] <= stats["eligible"]
    assert sum(stats["future_maneuvers"].values()) == stats["eligible"]
    assert stats["future_maneuvers"]["left"] > 0 and stats["future_maneuvers"]["right"] > 0
    # The paper's case under the defaults: measured on seeds 0-19, 0.096 in world version 3 (0.181 in version 2:
    # straight 4x as likely as each turn alone takes it to 0.135, the other version 3 options alone to 0.130;
    # seeds 20-99 in blocks of 20: 0.115, 0.087, 0.086, 0.095), so at least 0.08.
    assert stats["rate"] >= 0.08
    # A scene with only straight manoeuvres has no such cases.
    straight = replace(SyntheticWorldConfig(), maneuver_weights=(0.0, 1.0, 0.0), lanes_per_approach=(1, 1),
                       t_intersection_probability=0.0)
    assert compliance_stats(generate_scene(3, straight))["compliance_cases"] == 0


def test_compliance_stats_counts_a_hand_made_track():
    """One vehicle: straight at 10 m/s for 2 s, then a left quarter circle (R = 23 m) and straight on."""
    scene = generate_scene(0, replace(NOISE_FREE, num_steps=80))
    tr = scene.tracks
    T = tr.num_steps
    s = 10.0 * np.arange(T) * DT
    R, turn_start = 23.0, 20.0
    th = np.clip((s - turn_start) / R, 0, math.pi / 2)
    x = np.where(s < turn_start, s, turn_start + R * np.sin(th))
    y = np.where(s < turn_start, 0.0, R * (1 - np.cos(th)))
    beyond = s - turn_start - R * math.pi / 2
    x = np.where(beyond > 0, turn_start + R, x)
    y = np.where(beyond > 0, R + beyond, y)
    states = np.zeros((1, T, 6))
    states[0, :, 0], states[0, :, 1], states[0, :, V], states[0, :, HEADING] = x, y, 10.0, th
    scene.tracks = type(tr)(ids=["a"], object_types=["vehicle"], sizes=np.array([[4.5, 2.0]]), states=states,
                            valid=np.ones((1, T), dtype=bool))
    stats = compliance_stats(scene)
    # Eligible: t = 4 .. T-41. Reference: rotate the future into the actor frame by hand and apply
    # the documented history rule (heading change over t-4 .. t at most 0.1 rad).
    ts = range(4, T - 40)
    expected = 0
    for t in ts:
        fut = np.stack([x[t + 5 : t + 41 : 5] - x[t], y[t + 5 : t + 41 : 5] - y[t]], axis=1)
        c, sn = math.cos(-th[t]), math.sin(-th[t])
        fut = fut @ np.array([[c, -sn], [sn, c]]).T
        straight_hist = abs(th[t] - th[t - 4]) <= 0.1
        expected += straight_hist and classify_maneuver(fut) == "left"
    assert stats["eligible"] == len(ts)
    assert stats["compliance_cases"] == expected > 5


# ------------------------------------------------------------------------------------------ config
def test_config_knobs_shape_the_world():
    cfg = SyntheticWorldConfig(num_steps=30, lanes_per_approach=(1, 1), num_pedestrians=(0, 0),
                               num_cyclists=(0, 0), t_intersection_probability=1.0, num_vehicles=(3, 3))
    w = generate_world(5, cfg)
    assert w.kind == "T" and w.scene.tracks.num_steps == 30
    assert set(w.scene.tracks.object_types) <= set(VEHICLE_TYPES)
    # One lane per approach: that lane allows every manoeuvre the T offers (two per arm).
    finals = [lid for lid, lane in w.scene.map.lanes.items()
              if lid in w.lane_maneuvers and any(w.scene.map.lanes[s].is_intersection for s in lane.successors)]
    assert len(finals) == 3 and all(len(w.lane_maneuvers[lid]) == 2 for lid in finals)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"num_steps": 0}, "num_steps"),
        ({"lane_width": (3.8, 3.2)}, "lane_width"),
        ({"bus_probability": 1.5}, "bus_probability"),
        ({"position_noise": -0.1}, "position_noise"),
        ({"lanes_per_approach": (0, 2)}, "lanes_per_approach"),
        ({"maneuver_weights": (0.0, 0.0, 0.0)}, "maneuver_weights"),
        ({"noise_correlation": 1.0}, "noise_correlation"),
        ({"red_light_probability": -0.1}, "red_light_probability"),
        ({"red_until": (9.0, 2.0)}, "red_until"),
        ({"lane_width": [3.8, 3.2]}, "lane_width"),  # a JSON list (``--world``) is checked as a tuple
    ],
)
def test_config_rejects_bad_values(kwargs, field):
    with pytest.raises(ValueError, match=field):
        SyntheticWorldConfig(**kwargs)


def test_json_list_ranges_become_tuples():
    cfg = SyntheticWorldConfig(lane_width=[3.3, 3.6])
    assert cfg.lane_width == (3.3, 3.6) and cfg == SyntheticWorldConfig(lane_width=(3.3, 3.6))


def test_bad_seed_is_rejected():
    with pytest.raises(ValueError, match="seed"):
        generate_scene(-1)
