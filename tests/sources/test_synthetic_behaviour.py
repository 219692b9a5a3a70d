"""The synthetic world's behaviour options: lane changes (``lane_change_probability``) and left turners yielding to
oncoming traffic (``yield_to_oncoming``). Each does what it says, keeps the lane graph and the paper's compliance
case, never lets vehicles overlap where the car follower models them, leaves the world at its defaults as it was,
and the oracle draws its choices."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString

from scgan_zoo.data.samples import eligible_targets
from scgan_zoo.geometry import HEADING, wrap_angle
from scgan_zoo.metrics.functional.oracle import MATCH_THRESHOLD
from scgan_zoo.scene import DT
from scgan_zoo.schema import PAPER_LAYOUT, SampleConfig
from scgan_zoo.sources.synthetic import (
    LEFT,
    RIGHT,
    STRAIGHT,
    WORLD_V2_OPTIONS,
    WORLD_VERSION,
    OracleConfig,
    SyntheticOracle,
    SyntheticWorldConfig,
    compliance_stats,
    generate_scene,
    generate_world,
)
from scgan_zoo.sources.synthetic.layout import build_layout
from scgan_zoo.sources.synthetic.oracle import _LANE_CHANGE, _OPEN, _connector, _Draws
from scgan_zoo.sources.synthetic.simulation import CONFLICT_CLEARANCE, simulate, simulated_states
from scgan_zoo.sources.synthetic.traffic import draw_vehicle
from scgan_zoo.sources.synthetic.world import simulated_traffic

NOISE_FREE = SyntheticWorldConfig(
    position_noise=0.0, heading_noise=0.0, speed_noise=0.0, accel_noise=0.0, heading_rate_noise=0.0,
    pedestrian_position_noise=0.0, pedestrian_heading_noise=0.0,
)
CHANGES = replace(NOISE_FREE, lane_change_probability=1.0, lanes_per_approach=(2, 3))
DENSE = replace(CHANGES, num_vehicles=(30, 40))
YIELDS = replace(NOISE_FREE, yield_to_oncoming=True, maneuver_weights=(3.0, 1.0, 1.0), num_vehicles=(18, 26))


@pytest.fixture(scope="module")
def changing():
    return [(generate_world(s, CHANGES), *simulated_traffic(s, CHANGES)[1:]) for s in range(8)]


@pytest.fixture(scope="module")
def dense():
    return [simulated_traffic(s, DENSE)[1:] for s in range(8)]


@pytest.fixture(scope="module")
def yielding():
    return [simulated_traffic(s, YIELDS)[1:] for s in range(12)]


# ------------------------------------------------------------------------------------------ defaults
# Seeds 0-3, actors, valid states and the sums of the valid states' columns. Version 2 at its default config (main
# at 3d09e7b, before these options existed), reached since version 3 by `WORLD_V2_OPTIONS` (an option off draws
# nothing); version 3 at its defaults, so that a change of the default world cannot go unnoticed.
_V2 = {
    0: (19, 1995, [-190692.30764642693, -1005368.265683812, 10046.446463099162, -8.289497292911596,
                   -215.63778708595322, -8.201018856629231]),
    1: (26, 2795, [482967.77468249906, -856602.3796678496, 16287.89644678182, -1160.6501766997526,
                   423.71668026896754, 0.8312942105740067]),
    2: (21, 2086, [-417710.3978561234, 905463.443686439, 9533.727003957794, -802.1813952598325,
                   258.4370754889634, -61.14132490523488]),
    3: (25, 2701, [-532991.2050055931, -434688.24183347623, 11451.226534688343, -652.796993644142,
                   2427.0743244663304, 16.029303235378283]),
}
_FINGERPRINTS = {3: {
    0: (19, 2045, [-495110.5751464932, -898350.5938746841, 8838.999507410634, -34.50548513988837,
                   1931.0355072877835, -18.021881477462145]),
    1: (24, 2510, [1094748.21314219, 950210.5103429812, 10713.113413877027, -1344.8819926589833,
                   -1788.4801338409357, -52.692200687671566]),
    2: (19, 1927, [544742.897557034, 428916.76204155886, 10853.942601543376, -433.64757741638135,
                   720.6007285604132, 15.001720922183875]),
    3: (23, 2440, [4264.789838821235, -225949.2540048157, 10920.89217539632, -710.2094741302423,
                   -1459.2182886894507, 29.28273138744647]),
}}


def _assert_fingerprints(prints: dict, config: SyntheticWorldConfig) -> None:
    for seed, (actors, valid, sums) in prints.items():
        tr = generate_world(seed, config).scene.tracks
        assert (tr.num_actors, int(tr.valid.sum())) == (actors, valid)
        np.testing.assert_allclose(tr.states[tr.valid].sum(axis=0), sums, rtol=1e-9, atol=1e-6)


def test_the_v2_options_give_the_version_2_world_bit_for_bit():
    _assert_fingerprints(_V2, SyntheticWorldConfig(**WORLD_V2_OPTIONS))


def test_the_default_world_is_the_recorded_one_of_its_version():
    if WORLD_VERSION not in _FINGERPRINTS:
        pytest.fail(f"world version {WORLD_VERSION}: record its fingerprints of seeds 0-3 in _FINGERPRINTS")
    _assert_fingerprints(_FINGERPRINTS[WORLD_VERSION], SyntheticWorldConfig())


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"lane_change_probability": 1.5}, "lane_change_probability"),
        ({"lane_change_duration": (6.0, 3.0)}, "lane_change_duration"),
        ({"lane_change_duration": (0.0, 3.0)}, "lane_change_duration"),
        ({"yield_to_oncoming": 1}, "yield_to_oncoming"),
        ({"critical_gap": (-1.0, 4.0)}, "critical_gap"),
        ({"critical_gap": (0.0, 4.0)}, "critical_gap"),
    ],
)
def test_config_rejects_bad_behaviour_options(kwargs, field):
    with pytest.raises(ValueError, match=f"SyntheticWorldConfig.{field}"):
        SyntheticWorldConfig(**kwargs)


# ------------------------------------------------------------------------------------------ lane changes
def _neighbour_steps(world, path: list[int]) -> list[tuple[int, int]]:
    lanes = world.scene.map.lanes
    return [(a, b) for a, b in zip(path, path[1:], strict=False) if b in (lanes[a].left_neighbor, lanes[a].right_neighbor)]


def test_lane_paths_walk_the_graph_with_one_change_into_a_lane_that_allows_the_turn(changing):
    mandatory = discretionary = 0
    for world, *_ in changing:
        lanes = world.scene.map.lanes
        for tid, path in world.lane_paths.items():
            steps = _neighbour_steps(world, path)
            for a, b in zip(path, path[1:], strict=False):
                assert b in lanes[a].successors or (a, b) in steps, (tid, a, b)
            assert len(steps) <= 1
            connectors = [lid for lid in path if lanes[lid].is_intersection]
            assert len(connectors) <= 1
            if not steps:
                continue
            a, b = steps[0]
            assert not lanes[a].is_intersection and not lanes[b].is_intersection  # before the box
            assert a in world.lane_maneuvers and b in world.lane_maneuvers  # between incoming lanes of one arm
            if connectors:
                cid = connectors[0]
                turn = world.connector_turns[cid]
                assert lanes[cid].predecessors[0] in world.lane_maneuvers and turn in world.lane_maneuvers[b]
                if turn in world.lane_maneuvers[a]:
                    discretionary += 1
                else:
                    mandatory += 1
    assert mandatory >= 5 and discretionary >= 5, (mandatory, discretionary)


def _approach_line(lanes, layout, lid: int) -> np.ndarray:
    """``[P, 2]`` the centreline (in the frame of ``lanes``) of the whole incoming lane that segment ``lid`` is of."""
    chain = next(c for arm in layout.arms.values() for c in arm.in_chain if lid in c)
    return np.concatenate([lanes[chain[0]].centerline] + [lanes[c].centerline[1:] for c in chain[1:]])


def _along_and_across(line: np.ndarray, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For points ``xy`` [K, 2]: the arc length of their nearest point on the polyline ``line`` [P, 2], their signed
    distance from it (+: to the left when driving along it) and its direction there (rad), each [K]."""
    a, d = line[:-1], np.diff(line, axis=0)
    seg = np.linalg.norm(d, axis=1)
    u = d / seg[:, None]
    r = xy[:, None, :] - a[None]  # [K, P-1, 2]
    t = np.clip((r * u[None]).sum(-1), 0.0, seg[None])
    k = np.argmin(np.linalg.norm(r - t[..., None] * u[None], axis=-1), axis=1)
    rk, uk = r[np.arange(len(xy)), k], u[k]
    along = np.concatenate([[0.0], np.cumsum(seg)])[k] + t[np.arange(len(xy)), k]
    return along, uk[:, 0] * rk[:, 1] - uk[:, 1] * rk[:, 0], np.arctan2(uk[:, 1], uk[:, 0])


def test_lane_changes_are_smooth_and_end_centred_in_the_neighbour_lane(changing):
    """Measured on the track against the map: the signed distance from the centreline of the lane it leaves (the
    whole incoming lane's polyline: along a bent arm too) goes monotonically from ~0 to one lane width (up to its
    constant 0.15 m offset), with bounded lateral acceleration."""
    checked = bent = 0
    for world, layout, *_ in changing:
        lanes, tr = world.scene.map.lanes, world.scene.tracks
        for k, tid in enumerate(tr.ids):
            steps = _neighbour_steps(world, world.lane_paths.get(tid, []))
            if not steps:
                continue
            a, b = steps[0]
            own = _approach_line(lanes, layout, a)
            width = float(_along_and_across(own, lanes[b].centerline[:1])[1][0])  # signed: + to the left
            xy = tr.states[k, tr.valid[k], :2]
            along, across, direction = _along_and_across(own, xy)
            before = along < np.linalg.norm(np.diff(own, axis=0), axis=1).sum() - 1e-6
            xy, across, direction = xy[before], across[before], direction[before]  # up to the box
            lateral = across / width  # 0 on the lane it leaves, 1 on the neighbour
            assert 3.2 - 1e-6 <= abs(width) <= 3.8 + 1e-6
            moving = (lateral > 0.06) & (lateral < 0.94)
            if not (lateral[0] < 0.06 and lateral[-1] > 0.94):
                continue  # not observed over its whole move
            checked += 1
            bent += bool(np.ptp(np.unwrap(np.arctan2(*np.diff(own, axis=0).T[::-1]))) > 0.05)
            assert lateral.min() > -0.06 and lateral.max() < 1.06  # within its 0.15 m lateral offset of the lanes
            assert np.all(np.diff(lateral[moving]) > -1e-6)  # monotone: one move, never back
            run = np.flatnonzero(moving)
            assert run.size and np.all(np.diff(run) == 1)  # a single contiguous move
            y = lateral * abs(width)
            accel = np.abs(np.diff(y, 2)) / DT**2
            assert accel.max() < 1.6 * CHANGES.lateral_accel[1]  # the speed cap keeps it within the drivers' limit
            heading = tr.states[k, tr.valid[k], HEADING][before]
            assert np.abs(wrap_angle(heading - direction))[moving].max() < 0.3
    assert checked >= 15 and bent >= 3, (checked, bent)


def test_some_vehicles_change_lanes_and_none_overlap_outside_the_box(changing):
    changers = 0
    for _, layout, agents, sim in changing:
        changers += sum(ag.route.change is not None for ag in agents)
        assert _overlaps_outside_the_box(layout, agents, sim) == []
    assert changers >= 60


def test_in_dense_traffic_lane_changers_wait_for_room_and_nobody_overlaps(dense):
    """Where a lane change starts, the bumper gaps to the vehicles in the lane it joins (by the map: centre within
    half a lane width of that lane's centreline, heading its way): a few negative ones are two vehicles shifting
    side by side (one moving on out of that lane as the other moves in); without the gap check 11 % were negative
    and the 5th percentile -2.5 m (measured on these seeds)."""
    gaps = []
    for layout, agents, sim in dense:
        assert _overlaps_outside_the_box(layout, agents, sim) == []
        states, _ = simulated_states(agents, sim, layout)
        for i, ag in enumerate(agents):
            ch = ag.route.change
            if ch is None:
                continue
            k = np.flatnonzero(sim.valid[i, 1:] & sim.valid[i, :-1] & (sim.s[i, :-1] < ch.start) & (sim.s[i, 1:] >= ch.start))
            if k.size == 0:
                continue
            k = int(k[0]) + 1
            arm = next(a for a in layout.arms.values() if ag.route.lane_ids[0] in sum(a.in_chain, []))
            line = _approach_line(layout.lanes, layout, arm.in_chain[ch.to_lane][0])  # (along a bend too)
            length = np.linalg.norm(np.diff(line, axis=0), axis=1).sum()
            along, across, direction = _along_and_across(line, states[:, k, :2])
            for j, other in enumerate(agents):
                if j == i or not other.interacts or not sim.valid[j, k]:
                    continue
                heading_ok = abs(wrap_angle(states[j, k, HEADING] - direction[j])) < 0.5
                if heading_ok and abs(across[j]) < 0.5 * layout.width and 0 < along[j] < length:
                    gaps.append(abs(along[j] - along[i]) - 0.5 * (ag.length + other.length))
    g = np.array(gaps)
    assert g.size >= 150 and np.mean(g < 0) < 0.03 and np.percentile(g, 5) > 2.0, (g.size, np.mean(g < 0))


def _overlaps_outside_the_box(layout, agents, sim) -> list[tuple[int, int, int]]:
    """(i, j, step) where the rectangles of two vehicles heading the same way (shapely) intersect while both are on
    lanes outside the intersection box (shrunk by 0.1 m for the float noise of touching bumpers)."""
    states, _ = simulated_states(agents, sim, layout)
    veh = [i for i, ag in enumerate(agents) if ag.interacts]
    on_road = np.zeros(sim.valid.shape, dtype=bool)
    for i in veh:
        r = agents[i].route
        lane = r.lane_at[np.minimum((sim.s[i] / 0.5).astype(np.int64), len(r.lane_at) - 1)]
        on_road[i] = sim.valid[i] & ~np.array([layout.lanes[int(lid)].is_intersection for lid in lane])
    boxes = {i: _rectangles(states[i], agents[i].length - 0.1, agents[i].width - 0.1) for i in veh}
    out = []
    for n, i in enumerate(veh):
        for j in veh[n + 1 :]:
            both = on_road[i] & on_road[j]
            both &= np.abs(wrap_angle(states[i, :, HEADING] - states[j, :, HEADING])) < 0.5
            both &= np.linalg.norm(states[i, :, :2] - states[j, :, :2], axis=1) < 15.0
            t = np.flatnonzero(both)
            out += [(i, j, int(k)) for k in t[shapely.intersects(boxes[i][t], boxes[j][t])]]
    return out


def _rectangles(states: np.ndarray, length: float, width: float) -> np.ndarray:
    c, s = np.cos(states[:, HEADING]), np.sin(states[:, HEADING])
    u, v = np.stack([c, s], -1) * 0.5 * length, np.stack([-s, c], -1) * 0.5 * width
    p = states[:, None, :2] + np.stack([u + v, -u + v, -u - v, u - v], axis=1)
    return shapely.polygons(p)


def test_with_lane_changes_the_compliance_case_still_occurs():
    # the lane changes alone (version 2's world otherwise; the defaults' rate is test_synthetic's)
    cfg = SyntheticWorldConfig(**{**WORLD_V2_OPTIONS, "lane_change_probability": 0.5})
    stats = compliance_stats([generate_scene(s, cfg) for s in range(6)])
    assert stats["rate"] > 0.08 and stats["future_maneuvers"][LEFT] > 0 and stats["future_maneuvers"][RIGHT] > 0


# ------------------------------------------------------------------------------------------ yielding
def _zones(layout):
    """Independent of `conflict_zones`: (left connector, oncoming connector) -> arc-length ranges along each of
    the part of its centreline within `CONFLICT_CLEARANCE` of the other's, by shapely; oncoming: straight or
    right, starting opposite (heading 180 deg from the turner's start)."""
    turns = layout.connector_turns
    out = {}
    for cl, tl in turns.items():
        if tl != LEFT:
            continue
        line_l = LineString(layout.lanes[cl].centerline)
        h_l = _start_heading(layout.lanes[cl].centerline)
        for co, to in turns.items():
            if to not in (STRAIGHT, RIGHT) or abs(wrap_angle(_start_heading(layout.lanes[co].centerline) - h_l)) < 2.6:
                continue
            line_o = LineString(layout.lanes[co].centerline)
            part_l, part_o = line_l.intersection(line_o.buffer(CONFLICT_CLEARANCE)), line_o.intersection(
                line_l.buffer(CONFLICT_CLEARANCE))
            if part_l.is_empty:
                continue
            zl = [line_l.project(shapely.Point(p)) for p in shapely.get_coordinates(part_l)]
            zo = [line_o.project(shapely.Point(p)) for p in shapely.get_coordinates(part_o)]
            out[(cl, co)] = (min(zl), max(zl), min(zo), max(zo))
    return out


def _start_heading(line: np.ndarray) -> float:
    d = line[1] - line[0]
    return math.atan2(d[1], d[0])


def _occupancy(agents, sim, i, cid, lo, hi):
    """[T] whether agent i's body overlaps arc lengths lo .. hi of connector cid."""
    half = 0.5 * agents[i].length
    rel = sim.s[i] - agents[i].route.lane_start[cid]
    return sim.valid[i] & (rel + half > lo) & (rel - half < hi)


def _conflicts(layout, agents, sim):
    """Per (turner i, oncoming j): their connectors, their occupancy of the conflict area ([T] each) and how far
    j's front is from the area along its route ([T], m; negative: in or past it)."""
    zones = _zones(layout)
    conn = {i: _connector(layout, ag) for i, ag in enumerate(agents) if ag.interacts}
    for i, ci in conn.items():
        for j, cj in conn.items():
            z = zones.get((ci, cj))
            if z is not None:
                to_go = z[2] - (sim.s[j] - agents[j].route.lane_start[cj] + 0.5 * agents[j].length)
                occ_i, occ_j = _occupancy(agents, sim, i, ci, z[0], z[1]), _occupancy(agents, sim, j, cj, z[2], z[3])
                yield i, j, ci, occ_i, occ_j, to_go


def _entries(occ: np.ndarray) -> np.ndarray:
    return np.flatnonzero(occ[1:] & ~occ[:-1]) + 1


def test_no_left_turner_enters_the_conflict_area_while_an_oncoming_car_is_in_it(yielding):
    """From the first second on (at t=0 vehicles are placed along their routes without regard to crossing traffic)."""
    pairs = 0
    for layout, agents, sim in yielding:
        for i, j, _, occ_i, occ_j, _ in _conflicts(layout, agents, sim):
            pairs += bool(occ_i[10:].any() and occ_j[10:].any())
            for a, b in ((occ_i, occ_j), (occ_j, occ_i)):  # the turner waits while it is in; nor is it driven into
                entries = _entries(a)
                assert not b[entries[entries >= 10]].any(), (i, j)
    assert pairs >= 20
    for layout, agents, sim in yielding:  # and the queues behind waiting turners hold their distance
        assert _overlaps_outside_the_box(layout, agents, sim) == []
    # not vacuous: without yielding they do share it
    shared = 0
    for seed in range(12):
        layout, agents, sim = simulated_traffic(seed, replace(YIELDS, yield_to_oncoming=False))[1:]
        shared += sum(int((occ_i[10:] & occ_j[10:]).sum()) for *_, occ_i, occ_j, _ in _conflicts(layout, agents, sim))
    assert shared > 20


def _duel(oncoming_late: float, yields: bool, follower: bool = False):
    """One left turner from arm 0 (40 m before its conflict area at 8 m/s, critical gap 5 s), one straight car from
    arm 2 (10 m/s, reaching the area ``oncoming_late`` s after 5 s), and optionally a straight car 15 m behind the
    turner in its lane: a 4-way with one lane per approach and no signs. Returns the agents, their simulation and
    the pair's conflict area (`_zones`)."""
    cfg = SyntheticWorldConfig(**{**WORLD_V2_OPTIONS, "yield_to_oncoming": True}, lanes_per_approach=(1, 1),
                               t_intersection_probability=0.0, stop_sign_probability=0.0, crosswalk_probability=0.0)
    layout = build_layout(np.random.default_rng(0), cfg)
    rng, cache = np.random.default_rng(1), {}
    turner = draw_vehicle(rng, cfg, layout, cache, layout.arms[0], 0, maneuver=LEFT)
    onc = draw_vehicle(rng, cfg, layout, cache, layout.arms[2], 0, maneuver=STRAIGHT)
    behind = draw_vehicle(rng, cfg, layout, cache, layout.arms[0], 0, maneuver=STRAIGHT)
    ct, co = _connector(layout, turner), _connector(layout, onc)
    z = _zones(layout)[(ct, co)]
    z_turner, z_onc = turner.route.lane_start[ct] + z[0], onc.route.lane_start[co] + z[2]
    agents = [replace(turner, s_entry=z_turner - 40.0, v_entry=8.0, t_entry=0.0, critical_gap=5.0 if yields else math.nan),
              replace(onc, s_entry=z_onc - 10.0 * (5.0 + oncoming_late), v_entry=10.0, t_entry=0.0)]
    if follower:
        agents.append(replace(behind, s_entry=z_turner - 55.0, v_entry=8.0, t_entry=0.0))
    sim = simulate(agents, layout, 150)
    occ = [_occupancy(agents, sim, 0, ct, z[0], z[1]), _occupancy(agents, sim, 1, co, z[2], z[3])]
    return agents, sim, occ, z_turner


def test_a_left_turner_waits_for_an_oncoming_car_within_its_gap_and_goes_after_it_passes():
    # Arriving together: without yielding they share the conflict area, with it never.
    assert (lambda occ: (occ[0] & occ[1]).sum())(_duel(1.0, yields=False)[2]) >= 5
    assert not (lambda occ: (occ[0] & occ[1]).any())(_duel(1.0, yields=True)[2])
    # The oncoming car 4 s later, still within the turner's 5 s gap: it comes to rest before the area, goes once the
    # car has passed (within 2 s of its rear leaving), and the car behind it queues behind it.
    agents, sim, (occ_turner, occ_onc), z_turner = _duel(4.0, yields=True, follower=True)
    enter, passed = int(np.argmax(occ_turner)), int(np.flatnonzero(occ_onc)[-1])
    waiting = np.flatnonzero(sim.v[0, :enter] < 0.1)
    assert waiting.size >= 5 and (sim.s[0, waiting] + 0.5 * agents[0].length <= z_turner + 1e-6).all()
    assert passed < enter <= passed + 20
    assert not (occ_turner & occ_onc).any()
    gap = sim.s[0] - sim.s[2] - 0.5 * (agents[0].length + agents[2].length)
    assert (sim.v[2, waiting] < 0.5).any() and gap[: enter].min() > 0.5  # it waits behind, not through it
    # Without yielding the turner never stops (4 s later the car finds the area clear: no conflict either way).
    agents, sim, (occ_turner, occ_onc), _ = _duel(4.0, yields=False)
    assert sim.v[0, : int(np.argmax(occ_turner))].min() > 2.0 and not (occ_turner & occ_onc).any()


def test_yielding_keeps_the_compliance_case_and_stops_more_traffic():
    off = SyntheticWorldConfig(**WORLD_V2_OPTIONS)  # the yielding alone (the defaults' rate is test_synthetic's)
    on = replace(off, yield_to_oncoming=True)
    scenes = [generate_scene(s, on) for s in range(6)]
    assert compliance_stats(scenes)["rate"] > 0.08
    slow = {}
    for name, scs in (("on", scenes), ("off", [generate_scene(s, off) for s in range(6)])):
        veh = [(sc.tracks.states[i, sc.tracks.valid[i], 2]) for sc in scs for i, t in enumerate(sc.tracks.object_types)
               if t in ("vehicle", "bus")]
        slow[name] = float(np.mean(np.concatenate(veh) < 0.5))
    assert slow["on"] > slow["off"], slow


# ------------------------------------------------------------------------------------------ oracle
def test_a_draw_with_the_vehicles_own_choices_replays_its_track_with_both_options():
    cfg = replace(SyntheticWorldConfig(), lane_change_probability=0.7, yield_to_oncoming=True,
                  maneuver_weights=(2.0, 1.0, 1.0))
    changes = turns = checked = 0
    for seed in range(2):
        oracle = SyntheticOracle(seed, cfg, OracleConfig(futures=4, candidates=4))
        sim = oracle.sim
        for actor, t in eligible_targets(oracle.scene, SampleConfig(), 30):
            target = oracle.keep[actor]
            agent = oracle.agents[target]
            draws = _Draws(oracle.agents, target, [agent], oracle.layout)
            s, a = draws.rollout(sim, t - 4, t, t + 41)
            window = slice(t - 4, t + 41)
            assert np.array_equal(s[0], sim.s[target, window]) and np.array_equal(a[0], sim.a[target, window])
            checked += 1
            changes += agent.route.change is not None
            turns += bool(sim.committed[target, t - 4 : t + 41].any())
    assert checked >= 20 and changes >= 5 and turns >= 2, (checked, changes, turns)


def test_the_oracle_draws_the_lane_change_where_the_past_leaves_it_open():
    # the lane changes alone (version 2's world otherwise). At the defaults, on these seeds, only 1 open change had
    # futures a lane width apart, and with the red lights or the yielding off a logged right turn was missing from
    # 16 futures that all go straight (straight 4x as likely as a turn)
    cfg = SyntheticWorldConfig(**{**WORLD_V2_OPTIONS, "lane_change_probability": 0.5}, lanes_per_approach=(2, 3))
    small = OracleConfig(futures=16, candidates=64)
    open_, pinned, lateral_spread = 0, 0, []
    for seed in (0, 1):
        oracle = SyntheticOracle(seed, cfg, small)
        again = SyntheticOracle(seed, cfg, small)
        for n, (actor, t) in enumerate(eligible_targets(oracle.scene, SampleConfig(), 25)):
            target = oracle.keep[actor]
            agent, s_t = oracle.agents[target], oracle.sim.s[target, t]
            change = agent.route.change
            begun = change is not None and s_t >= change.start
            far = s_t + 20.0 < agent.route.stop_s - 10.0
            if s_t >= agent.route.stop_s or (begun and n % 4) or not (begun or far):
                continue  # past the stop line, or (to keep it short) most begun ones and those near the line
            f = oracle.futures(actor, t, PAPER_LAYOUT)
            if n % 4 == 0:  # deterministic (another oracle, other samples before it)
                g = again.futures(actor, t, PAPER_LAYOUT)
                assert np.array_equal(f.xy_world, g.xy_world) and f.maneuvers == g.maneuvers
            logged = oracle.world.scene.tracks.states[actor, t + np.arange(5, 41, 5), :2]
            nearest = np.linalg.norm(f.xy_world - logged, axis=-1).max(axis=-1).min()
            path = oracle.world.lane_paths[oracle.scene.tracks.ids[actor]]
            turn = next((oracle.world.connector_turns[lid] for lid in path if lid in oracle.world.connector_turns), None)
            if turn is not None:
                assert turn in f.maneuvers  # the logged manoeuvre is among the futures'
            # lateral positions of the futures across the approach (its direction at t_c), from the logged ones
            h = oracle.scene.tracks.states[actor, t, HEADING]
            across = (f.xy_world - logged) @ np.array([-math.sin(h), math.cos(h)])
            if begun:
                pinned += 1  # begun: every draw makes the logged change, so one future is close to the logged one
                assert nearest <= MATCH_THRESHOLD
                assert {d.lane_change for d in oracle._cache[(actor, _LANE_CHANGE)].agents} == {agent.lane_change}
            else:
                open_ += 1  # open: drawn again (some draws change lanes, some do not) ...
                assert {d.lane_change is None for d in oracle._cache[(actor, _OPEN)].agents} == {True, False}
                # ... and only changes still to come are kept: 0.5 s on, no future has moved across yet
                assert np.abs(across[:, 0]).max() < 0.5
                lateral_spread.append(np.ptp(across[:, -1]))
    assert open_ >= 10 and pinned >= 3, (open_, pinned)
    # where the change is open, the futures disagree on the lane: some end a lane width across from others
    assert np.sum(np.array(lateral_spread) > 2.5) >= 3, lateral_spread


def test_with_angled_and_bent_roads_too_the_paths_walk_the_graph_and_nobody_overlaps():
    cfg = replace(DENSE, yield_to_oncoming=True, arm_angle_jitter=15.0, curved_arm_probability=0.7)
    changed = 0
    for seed in range(4):
        world = generate_world(seed, cfg)
        layout, agents, sim = simulated_traffic(seed, cfg)[1:]
        lanes = world.scene.map.lanes
        for path in world.lane_paths.values():
            steps = _neighbour_steps(world, path)
            assert len(steps) <= 1 and all(b in lanes[a].successors or (a, b) in steps for a, b in zip(path, path[1:],
                                                                                                      strict=False))
            changed += len(steps)
        assert _overlaps_outside_the_box(layout, agents, sim) == []
    assert changed >= 20
