"""The synthetic world's distribution oracle: a draw with the vehicle's own choices replays the world, the
oracle holds the logged future's manoeuvre and a future close to it, starts from the history, stays on the
road, follows the world's options and is deterministic."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon

from scgan_zoo.data.samples import eligible_targets
from scgan_zoo.geometry import HEADING, V, X, Y, world_to_actor
from scgan_zoo.metrics.functional.oracle import MATCH_THRESHOLD
from scgan_zoo.schema import PAPER_LAYOUT, SampleConfig, TimeLayout
from scgan_zoo.sources.synthetic import (
    LEFT,
    RIGHT,
    OracleConfig,
    OracleFutures,
    SyntheticOracle,
    SyntheticWorldConfig,
    classify_maneuver,
    generate_world,
)
from scgan_zoo.sources.synthetic.oracle import _OPEN, _connector, _Draws

STRIDE = 25  # every 25th eligible step of each vehicle: ~80 samples over the two worlds
WORLDS = {"default": (1, SyntheticWorldConfig()), "stop signs": (3, SyntheticWorldConfig(stop_sign_probability=1.0)),
          "red lights": (2, SyntheticWorldConfig(red_light_probability=1.0, red_until=(3.0, 6.0))),
          "angled, bent roads": (4, SyntheticWorldConfig(arm_angle_jitter=15.0, curved_arm_probability=1.0))}
FUTURE_STEPS = np.arange(5, 41, 5)  # the paper layout's future rows


@dataclass
class Case:
    oracle: SyntheticOracle
    actor: int
    t: int
    futures: OracleFutures

    @property
    def pose(self) -> tuple[np.ndarray, float]:
        st = self.oracle.scene.tracks.states[self.actor, self.t]
        return st[[X, Y]], float(st[HEADING])

    def logged_future(self) -> np.ndarray:
        """``[T, 2]`` the logged (noisy) future in the sample's actor frame, as `SampleBuilder` makes it."""
        st = self.oracle.scene.tracks.states[self.actor]
        return world_to_actor(st[self.t + FUTURE_STEPS, :2], *self.pose)

    def oracle_futures(self) -> np.ndarray:
        return self.futures.in_actor_frame(*self.pose)

    def logged_turn(self) -> str | None:
        """The manoeuvre of the connector on the vehicle's observed lane path (`generate_world`'s ground truth);
        None if the scene ends (or its stop sign holds it) before it gets there."""
        world = self.oracle.world
        path = world.lane_paths[self.oracle.scene.tracks.ids[self.actor]]
        return next((world.connector_turns[lid] for lid in path if lid in world.connector_turns), None)


def reachable_lanes(oracle: SyntheticOracle, actor: int, t: int) -> tuple[int, int, list[int]]:
    """The arm, the incoming lane track ``actor`` is on at step ``t`` and the lanes whose manoeuvres it may still take
    (the world's rule, `draw_vehicle`): the lane it changed into once its lane change has begun, else its own lane
    and, where the world has lane changes, its neighbours on the approach (a lane change moves into an adjacent
    lane)."""
    agent = oracle.agents[oracle.keep[actor]]
    arm, lane, _ = oracle._turn_of[_connector(oracle.layout, agent)]  # the lane it takes the connector from
    change = agent.route.change
    if change is not None and oracle.sim.s[oracle.keep[actor], t] >= change.start:
        return arm, lane, [lane]
    lane = agent.lane_change.from_lane if agent.lane_change is not None else lane
    if oracle.world_config.lane_change_probability == 0:
        return arm, lane, [lane]
    return arm, lane, [j for j in (lane - 1, lane, lane + 1) if 0 <= j < oracle.layout.arms[arm].n_in]


@pytest.fixture(scope="module")
def cases() -> list[Case]:
    out = []
    for seed, cfg in WORLDS.values():
        oracle = SyntheticOracle(seed, cfg)
        for actor, t in eligible_targets(oracle.scene, SampleConfig(), STRIDE):
            out.append(Case(oracle, actor, t, oracle.futures(actor, t, PAPER_LAYOUT)))
    return out


def test_a_draw_with_the_vehicles_own_choices_replays_its_track() -> None:
    # The re-simulation is the world's: with the logged vehicle's own parameters, among the replayed traffic,
    # it reproduces the simulated track step for step (leaders, curves and stop-sign waits included).
    stop_events = checked = 0
    red = SyntheticWorldConfig(red_light_probability=1.0, red_until=(3.0, 6.0))
    for seed, cfg in ((0, WORLDS["stop signs"][1]), (1, WORLDS["stop signs"][1]), (3, WORLDS["stop signs"][1]),
                      (0, red), (2, red)):
        oracle = SyntheticOracle(seed, cfg)
        sim = oracle.sim
        for k, (actor, t) in enumerate(eligible_targets(oracle.scene, SampleConfig())):
            target = oracle.keep[actor]
            window = slice(t - 4, t + 41)
            waits = bool(np.diff(sim.stop_timer[target, window]).any() or np.diff(sim.stopping[target, window]).any())
            if not waits and k % 60:
                continue
            draws = _Draws(oracle.agents, target, [oracle.agents[target]], oracle.layout)
            s, a = draws.rollout(sim, t - 4, t, t + 41)
            assert np.array_equal(s[0], sim.s[target, window]) and np.array_equal(a[0], sim.a[target, window])
            stop_events += waits
            checked += 1
    assert stop_events >= 6 and checked >= 30, (stop_events, checked)


def test_every_step_of_the_combined_options_replays_from_the_logged_state() -> None:
    # The default world runs every option at once (red lights, yielding, lane changes). From the logged state at any
    # step, a draw with the vehicle's own choices takes the world's next two steps: a red light it rolled through
    # holds it at no stop line (whose NaN gap would void its yield), and the acceleration its yield rule reads as
    # an oncoming vehicle is the logged one, not the one the previous rollout left (hence the steps in reverse).
    checked = 0
    for seed in (1, 3):
        oracle = SyntheticOracle(seed, SyntheticWorldConfig())
        sim = oracle.sim
        for i, agent in enumerate(oracle.agents):
            steps = np.flatnonzero(sim.valid[i])
            if agent.object_type == "cyclist" or steps.size < 3:
                continue
            draws = _Draws(oracle.agents, i, [agent], oracle.layout)
            for t in steps[-3::-1]:
                _, a = draws.rollout(sim, int(t), int(t), int(t) + 2)
                assert np.array_equal(a[0], sim.a[i, t : t + 2]), (seed, i, t)
                checked += 1
    assert checked >= 3000, checked


def test_a_drawn_stop_lies_on_the_draws_own_route() -> None:
    # Whether a stop line holds the vehicle is kept; where it stops is the world's rule (half its length and 0.5 m
    # before the stop line) on the route of the draw, which with another lane change (or none) meets the stop
    # line at another arc length than the logged route.
    oracle = SyntheticOracle(3, SyntheticWorldConfig())
    elsewhere = 0
    for actor in sorted({a for a, _ in eligible_targets(oracle.scene, SampleConfig(), 50)}):
        logged = oracle.agents[oracle.keep[actor]]
        if not math.isfinite(logged.stop_s):
            continue
        for d in oracle._draws(actor, _OPEN).agents:
            assert d.stop_s == d.route.stop_s - 0.5 * logged.length - 0.5
            elsewhere += abs(d.route.stop_s - logged.route.stop_s) > 0.05
    assert elsewhere >= 100, elsewhere


def test_the_history_weights_are_the_tracker_noise_likelihood() -> None:
    # AR(1) noise of std sigma and correlation rho per step over 5 consecutive rows: a constant misfit c has
    # log-likelihood -c^2 / (2 sigma^2) * 1' R^-1 1 with 1' R^-1 1 = (n (1 - rho) + 2 rho) / (1 + rho) (the
    # tridiagonal AR(1) precision summed); without correlation it is -sum(d^2) / (2 sigma^2).
    offsets = np.arange(-4, 1)
    observed = np.array([0.3, 0.2, 0.1, 0.0, -0.1])
    for rho, sigma in ((0.9, 0.2), (0.0, 0.1)):
        oracle = SyntheticOracle(2, SyntheticWorldConfig(num_vehicles=(3, 3), num_steps=20, accel_noise=sigma,
                                                         noise_correlation=rho))
        misfit = np.array([[0.0] * 5, [0.1] * 5, [0.0, 0.1, -0.1, 0.1, 0.0]])
        w = oracle._history_weights(observed + misfit, observed, offsets)
        if rho:
            log_lik = -0.5 * np.array([0.0, 0.01, np.nan]) / sigma**2 * (5 * (1 - rho) + 2 * rho) / (1 + rho)
            assert w[1] / w[0] == pytest.approx(math.exp(log_lik[1]), rel=1e-9)
        else:
            log_lik = -0.5 * (misfit**2).sum(axis=1) / sigma**2
            np.testing.assert_allclose(w, np.exp(log_lik) / np.exp(log_lik).sum(), rtol=1e-9)
    noise_free = SyntheticOracle(2, SyntheticWorldConfig(num_vehicles=(3, 3), num_steps=20, accel_noise=0.0))
    w = noise_free._history_weights(observed + np.array([[0.0] * 5, [0.05] * 5]), observed, offsets)
    assert 0.0 < w[1] < w[0]  # noise-free tracks: the floor keeps near misses, not only exact hits


def test_the_oracle_holds_the_logged_manoeuvre_and_a_future_close_to_the_logged_one(cases: list[Case]) -> None:
    nearest, turning, same_class, lane_level = [], {LEFT: 0, RIGHT: 0}, [], 0
    for c in cases:
        logged, futures = c.logged_future(), c.oracle_futures()
        if c.logged_turn() is not None:  # lane level: the manoeuvre the vehicle was seen to make was drawn
            assert c.logged_turn() in c.futures.maneuvers
            lane_level += 1
        nearest.append(np.linalg.norm(futures - logged, axis=-1).max(axis=-1).min())
        kind = classify_maneuver(logged)
        if kind in turning:  # the logged future turns: so does some oracle future (by its route and by its path)
            turning[kind] += 1
            assert kind in [m for m, _ in zip(c.futures.maneuvers, futures, strict=True)]
            same_class.append(kind in {classify_maneuver(f) for f in futures})
    assert min(turning.values()) >= 3 and lane_level >= 30, (turning, lane_level)
    # Every logged future is matched by an oracle future within the metrics' 2 m at every point (the noise-free
    # replay is tracker noise away), typically much closer; a future at the wrong times (one 0.1 s step off is
    # ~1 m at these speeds) would not be. `classify_maneuver` may put a path near its thresholds on the other side.
    assert max(nearest) <= MATCH_THRESHOLD
    assert np.median(nearest) < 0.3
    assert np.mean(same_class) >= 0.9


def test_the_manoeuvre_is_drawn_again_only_before_the_connector(cases: list[Case]) -> None:
    open_lanes = []
    for c in cases:
        o, target = c.oracle, c.oracle.keep[c.actor]
        agent = o.agents[target]
        arm, lane, lanes = reachable_lanes(o, c.actor, c.t)
        # only what the lanes it may still take allow
        assert set(c.futures.maneuvers) <= set().union(*(o.layout.arms[arm].allowed[j] for j in lanes))
        allowed = o.layout.arms[arm].allowed[lane]
        connector = _connector(o.layout, agent)
        if o.sim.s[target, c.t] >= agent.route.lane_start[connector]:  # in the connector: its path shows the turn
            assert set(c.futures.maneuvers) == {o.layout.connector_turns[connector]}
        elif len(allowed) > 1:
            open_lanes.append(len(set(c.futures.maneuvers)) > 1)
    # Before the connector on a lane with a choice, the history pins the manoeuvre only close to the turn
    # (a turning driver slows down for it): most such samples keep several. (A neighbour's manoeuvres add little:
    # they need a lane change (lane_change_probability) still to begin after t_c, then that lane's weights.)
    assert len(open_lanes) >= 20 and np.mean(open_lanes) >= 0.5


def test_every_future_starts_consistently_with_the_history(cases: list[Case]) -> None:
    # Constant velocity from the history's last state reaches (v * 0.5 s, 0) at the first future point. Any future
    # of the world is within: 1/2 * 8 m/s^2 * (0.5 s)^2 = 1.0 m along (the car follower brakes at most 8 m/s^2,
    # accelerates at most 2.5), 1/2 * 3 m/s^2 * (0.5 s)^2 = 0.375 m across (curve speeds keep the lateral
    # acceleration within the drivers' 3 m/s^2), and the tracker noise of the pose and speed the extrapolation
    # starts from (~3 std: 0.21 m position, 0.03 rad * 4 m heading, 0.3 m/s * 0.5 s speed): 1.9 m.
    bound = 1.0 + 0.375 + 0.21 + 0.12 + 0.15
    worst = 0.0
    for c in cases:
        speed = c.oracle.scene.tracks.states[c.actor, c.t, V]
        first = c.oracle_futures()[:, 0]
        worst = max(worst, float(np.linalg.norm(first - [speed * 0.5, 0.0], axis=-1).max()))
    assert worst <= bound


def test_futures_stay_on_the_drivable_areas_while_on_the_map(cases: list[Case]) -> None:
    for oracle in {id(c.oracle): c.oracle for c in cases}.values():
        area = shapely.union_all([Polygon(p) for p in oracle.scene.map.drivable_areas])
        tracks = oracle.scene.tracks
        vehicles = [i for i, typ in enumerate(tracks.object_types) if typ in ("vehicle", "bus")]
        logged = tracks.states[vehicles][tracks.valid[vehicles]][:, :2]
        # the world's own traffic: inside, up to its tracker noise (0.07 m std)
        assert shapely.distance(area, shapely.points(logged)).max() < 0.5
        for c in (c for c in cases if c.oracle is oracle):
            f = c.futures
            on = shapely.points(f.xy_world[f.on_route])
            assert shapely.contains(area, on).all()  # noise-free centreline paths, a 0.15 m lateral offset at most
            # off the map only at the end: a future leaves its route once, continuing straight beyond its exit
            assert (np.diff(f.on_route.astype(int), axis=1) <= 0).all()
    off = np.mean([(~c.futures.on_route).mean() for c in cases])
    assert off < 0.02


def test_the_oracle_follows_the_worlds_options() -> None:
    # Every vehicle turns left from a lane that allows it (maneuver_weights; a lane without a left turn gives any of
    # its own, uniformly), at a low speed limit: the oracle draws the same, among the lanes the vehicle may still
    # take (its own, or a neighbour through a lane change).
    cfg = SyntheticWorldConfig(maneuver_weights=(1.0, 0.0, 0.0), speed_limit=(6.0, 6.0))
    oracle = SyntheticOracle(1, cfg, OracleConfig(futures=8, candidates=32))
    checked = left_only = 0
    for actor, t in eligible_targets(oracle.scene, SampleConfig(), 30):
        f = oracle.futures(actor, t, PAPER_LAYOUT)
        arm, _, lanes = reachable_lanes(oracle, actor, t)
        allowed = [oracle.layout.arms[arm].allowed[j] for j in lanes]
        weighted = set().union(*({LEFT} if LEFT in a else a for a in allowed))
        assert set(f.maneuvers) <= weighted
        if LEFT in set().union(*allowed):  # the weights rule something out that the lanes allow
            checked += weighted != set().union(*allowed)
            if weighted == {LEFT}:
                assert set(f.maneuvers) == {LEFT}
                left_only += 1
        # desired speeds are at most 1.05 x the limit and the car follower never exceeds its desired speed
        start = oracle.sim.v[oracle.keep[actor], t]
        travelled = np.linalg.norm(np.diff(f.xy_world, axis=1), axis=-1).sum(axis=1)
        assert travelled.max() <= max(start, 1.05 * 6.0) * 3.5 + 0.1
    assert checked >= 3 and left_only >= 3, (checked, left_only)


def test_the_futures_weights_and_frame(cases: list[Case]) -> None:
    K = OracleConfig().futures
    for c in cases[:20]:
        f = c.futures
        J = len(f.weights)
        assert f.weights.dtype == np.float32 and f.xy_world.shape == (J, 8, 2) and 1 <= J <= K
        assert math.isclose(float(f.weights.sum()), 1.0, rel_tol=1e-6)
        np.testing.assert_allclose(f.weights * K, np.rint(f.weights * K), atol=1e-4)  # counts of K draws
        assert len({f.xy_world[j].tobytes() for j in range(J)}) == J  # equal draws merged
        assert 1.0 <= f.effective_draws <= OracleConfig().candidates
        local = c.oracle_futures()
        assert local.dtype == np.float32 and local.shape == (J, 8, 2)
        # the actor frame: rotating back and adding the pose gives the world positions
        origin, heading = c.pose
        rot = np.array([[math.cos(heading), -math.sin(heading)], [math.sin(heading), math.cos(heading)]])
        np.testing.assert_allclose(local.astype(np.float64) @ rot.T + origin, f.xy_world, atol=1e-3)


def test_deterministic_in_any_order_and_the_world_untouched(cases: list[Case]) -> None:
    seed, cfg = WORLDS["stop signs"]
    mine = [c for c in cases if c.oracle.seed == seed][:12]
    before = generate_world(seed, cfg).scene.tracks.states
    again = SyntheticOracle(seed, cfg)
    for c in reversed(mine):  # another order: the per-actor draws do not depend on it
        f = again.futures(c.actor, c.t, PAPER_LAYOUT)
        assert np.array_equal(f.xy_world, c.futures.xy_world) and np.array_equal(f.weights, c.futures.weights)
        assert f.maneuvers == c.futures.maneuvers
    assert np.array_equal(generate_world(seed, cfg).scene.tracks.states, before)
    # (observed over that layout's longer history: the vehicles of the default world may enter late)
    late = next(c for c in mine if c.t >= 7 and c.oracle.sim.valid[c.oracle.keep[c.actor], c.t - 7 : c.t + 1].all())
    other = again.futures(late.actor, late.t, TimeLayout(8, 0.1, 4, 1.0))
    assert other.xy_world.shape[1] == 4  # the sample's time layout (8 past states, 4 points 1 s apart)


def test_bad_requests_are_refused() -> None:
    oracle = SyntheticOracle(2, SyntheticWorldConfig(num_vehicles=(3, 4), num_pedestrians=(1, 1), num_steps=60))
    pedestrian = oracle.scene.tracks.object_types.index("pedestrian")
    with pytest.raises(ValueError, match="draws vehicles"):
        oracle.futures(pedestrian, 10, PAPER_LAYOUT)
    actor, t = eligible_targets(oracle.scene, SampleConfig())[0]
    with pytest.raises(ValueError, match="needs steps"):
        oracle.futures(actor, oracle.scene.tracks.num_steps - 10, PAPER_LAYOUT)
    with pytest.raises(ValueError, match="is the oracle of synth-000002"):
        oracle.sample_entries(actor, t, {"meta": {"scene_id": "synth-000003"}})
    with pytest.raises(ValueError, match="candidates must be"):
        OracleConfig(futures=32, candidates=16)
    with pytest.raises(ValueError, match="futures must be"):
        OracleConfig(futures=0)
