"""Who drives where, and how: the vehicles, buses and cyclists, each with its manoeuvre, route and driver.

* **Vehicles** (and ``bus_probability`` buses) pick an approach lane, a manoeuvre that lane allows
  (``maneuver_weights``) and the exit lane of that connector; they follow the centrelines approach ->
  connector -> exit (a `Route`, resampled every `GRID` metres) with a small constant lateral offset.
  Each has its own size, desired speed (``desired_speed_factor`` x the scene's ``speed_limit``; buses
  slower), comfort limits (``lateral_accel``, a braking comfort) and IDM parameters (maximum
  acceleration, headway, minimum gap), and a per-route speed cap: the desired speed, limited on curves to
  ``sqrt(a_lat / curvature)`` and back-propagated with the comfortable deceleration, so vehicles slow
  down *before* turns. A vehicle on an approach with a stop sign (``stop_sign_probability``) stops at the
  line for 1-2 s, unless it starts too close to stop comfortably. With ``red_light_probability`` (off by
  default) an arm may have a red light that turns green at a time drawn from ``red_until``: its vehicles stop at
  the line (same rule) and queue behind each other until then, and go at green (after their dwell too where
  the arm also has a stop sign).
* **Arrival times**: each vehicle is given a target arrival time at its stop line drawn from
  ``arrival_window`` (seconds of scene time) and is placed (or made to enter) accordingly (see the
  package's "Scene-compliance cases").
* **Cyclists** (context actors, never prediction targets) ride the right edge of a rightmost lane
  straight through or turning right, ignored by the car follower.

How they then move is `scgan_zoo.sources.synthetic.simulation`'s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from scgan_zoo.sources.synthetic.config import MANEUVERS, RIGHT, STRAIGHT, SyntheticWorldConfig
from scgan_zoo.sources.synthetic.layout import Arm, Layout

GRID = 0.5  # metres between samples of a route's resampled path


@dataclass
class Route:
    """A lane path resampled every ``GRID`` metres (local frame)."""

    lane_ids: list[int]
    lane_start: dict[int, float]  # lane id -> route arc length where it starts
    length: float
    xy: np.ndarray  # [G, 2]
    heading: np.ndarray  # [G] unwrapped
    curvature: np.ndarray  # [G]
    lane_at: np.ndarray  # [G] lane id at each grid sample
    stop_s: float  # arc length of the approach's end (stop line)


def _route(layout: Layout, lane_ids: list[int], stop_lane: int) -> Route:
    pts = [layout.lanes[lane_ids[0]].centerline]
    pts += [layout.lanes[lid].centerline[1:] for lid in lane_ids[1:]]
    p = np.concatenate(pts, axis=0)
    step = np.diff(p, axis=0)
    cum = np.concatenate([[0.0], np.cumsum(np.sqrt(step[:, 0] ** 2 + step[:, 1] ** 2))])
    starts = np.concatenate([[0.0], np.cumsum([layout.lane_lengths[lid] for lid in lane_ids])])
    g = np.arange(0.0, cum[-1] + GRID, GRID)
    xy = np.stack([np.interp(g, cum, p[:, 0]), np.interp(g, cum, p[:, 1])], axis=1)
    d = np.empty_like(xy)
    d[1:-1] = xy[2:] - xy[:-2]
    d[0], d[-1] = xy[1] - xy[0], xy[-1] - xy[-2]
    heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    dh = np.diff(heading) / GRID
    kappa = np.concatenate([dh[:1], 0.5 * (dh[1:] + dh[:-1]), dh[-1:]])
    kappa = np.convolve(np.pad(kappa, 2, mode="edge"), np.ones(5) / 5, mode="valid")  # polyline kinks
    lane_idx = np.minimum(np.searchsorted(starts, g, side="right") - 1, len(lane_ids) - 1)
    return Route(
        lane_ids=list(lane_ids),
        lane_start={lid: float(starts[i]) for i, lid in enumerate(lane_ids)},
        length=float(cum[-1]),
        xy=xy,
        heading=heading,
        curvature=kappa,
        lane_at=np.asarray(lane_ids)[lane_idx],
        stop_s=float(starts[lane_ids.index(stop_lane) + 1]),
    )


@dataclass
class Agent:
    object_type: str
    route: Route
    length: float
    width: float
    lateral_offset: float
    speed_cap: np.ndarray  # [G] desired speed along the route (curve limits, braking ahead)
    a_max: float
    b_comf: float
    headway: float
    min_gap: float
    interacts: bool  # follows leaders and is a leader for others (False for cyclists)
    s_entry: float
    t_entry: float
    v_entry: float
    stop_s: float  # where to stop (centre position), nan if no stop sign or red light holds it
    stop_dwell: float  # s to wait at rest at a stop sign (0 at a red light without one)
    release_time: float = 0.0  # scene time (s) before which it may not leave its stop line (a red light's green)


def _speed_cap(route: Route, v_des: float, a_lat: float, b: float) -> np.ndarray:
    """Desired speed, capped on curves, lowered ahead of caps so braking stays within ``b``."""
    v_lim = np.minimum(v_des, np.sqrt(a_lat / np.maximum(np.abs(route.curvature), 1e-6)))
    g = np.arange(v_lim.shape[0]) * GRID
    # v(s)^2 = min_{s' >= s} v_lim(s')^2 + 2 b (s' - s): a reversed running minimum.
    q = v_lim**2 + 2 * b * g
    return np.sqrt(np.maximum(np.minimum.accumulate(q[::-1])[::-1] - 2 * b * g, 0.0))


def _pick(rng: np.random.Generator, options: list[str], weights: list[float]) -> str:
    """One of ``options`` with probability proportional to ``weights`` (uniform if all are 0)."""
    total = sum(weights)
    if total <= 0:
        return options[int(rng.integers(len(options)))]
    u, acc = rng.random() * total, 0.0
    for option, w in zip(options, weights, strict=True):
        acc += w
        if u < acc:
            return option
    return options[-1]


def _route_for(layout: Layout, cache: dict[int, Route], arm: Arm, lane: int, maneuver: str) -> Route:
    cid = layout.connectors[(arm.k, lane, maneuver)]
    if cid not in cache:
        exit_arm, j = layout.connector_exit[cid]
        ids = arm.in_chain[lane] + [cid] + layout.arms[exit_arm].out_chain[j]
        cache[cid] = _route(layout, ids, arm.in_chain[lane][-1])
    return cache[cid]


def spawn_vehicles(rng: np.random.Generator, cfg: SyntheticWorldConfig, layout: Layout) -> list[Agent]:
    cache: dict[int, Route] = {}
    approaches = [(arm, i) for arm in layout.arms.values() for i in range(arm.n_in)]
    agents = []
    for _ in range(int(rng.integers(cfg.num_vehicles[0], cfg.num_vehicles[1] + 1))):
        arm, lane = approaches[int(rng.integers(len(approaches)))]
        agents.append(draw_vehicle(rng, cfg, layout, cache, arm, lane))
    return agents


def draw_vehicle(rng: np.random.Generator, cfg: SyntheticWorldConfig, layout: Layout, cache: dict[int, Route],
                 arm: Arm, lane: int, maneuver: str | None = None, bus: bool | None = None) -> Agent:
    """A vehicle on incoming lane ``lane`` of ``arm`` with every choice of its own drawn: the manoeuvre, the
    type, its size and driver parameters, its entry. ``maneuver`` / ``bus`` given: those instead (their draws
    are still made), as the oracle (`scgan_zoo.sources.synthetic.oracle`) draws what a vehicle's past leaves
    open; a new random choice of a vehicle belongs here, so that the oracle draws it too."""
    weights = dict(zip(MANEUVERS, cfg.maneuver_weights, strict=True))
    options = [m for m in MANEUVERS if m in arm.allowed[lane]]
    drawn = _pick(rng, options, [weights[m] for m in options])
    route = _route_for(layout, cache, arm, lane, drawn if maneuver is None else maneuver)
    drawn_bus = bool(rng.random() < cfg.bus_probability)
    bus = drawn_bus if bus is None else bus
    if bus:
        length, width, a_lat = rng.uniform(11.0, 13.0), rng.uniform(2.5, 2.6), rng.uniform(1.0, 1.5)
        v_des, a_max = layout.speed_limit * rng.uniform(0.7, 0.9), rng.uniform(0.8, 1.2)
    else:
        length, width, a_lat = rng.uniform(4.0, 5.2), rng.uniform(1.75, 2.05), rng.uniform(*cfg.lateral_accel)
        v_des, a_max = layout.speed_limit * rng.uniform(*cfg.desired_speed_factor), rng.uniform(1.2, 2.5)
    b_comf = float(rng.uniform(1.5, 2.5))
    cap = _speed_cap(route, float(v_des), float(a_lat), b_comf)
    t_arr = float(rng.uniform(*cfg.arrival_window))
    v_entry = float(v_des * rng.uniform(0.8, 1.0))
    s_entry = route.stop_s - v_entry * t_arr
    t_entry = 0.0
    if s_entry < 0.0:
        s_entry, t_entry = 0.0, -s_entry / v_entry
    stop_at = route.stop_s - 0.5 * float(length) - 0.5
    # A vehicle that starts too close to the line to stop comfortably rolls through (a stop sign or a red light).
    red_until = layout.red_until.get(arm.k, 0.0)
    stop = (arm.stop_sign or red_until > 0) and stop_at - s_entry > v_entry**2 / (2 * b_comf)
    return Agent(
        object_type="bus" if bus else "vehicle", route=route, length=float(length), width=float(width),
        lateral_offset=float(rng.uniform(-0.15, 0.15)), speed_cap=cap, a_max=float(a_max), b_comf=b_comf,
        headway=float(rng.uniform(1.0, 1.8)), min_gap=float(rng.uniform(1.5, 3.0)), interacts=True,
        s_entry=float(s_entry), t_entry=t_entry, v_entry=v_entry,
        stop_s=stop_at if stop else math.nan,
        # (drawn in any case, to keep the random stream; a red light alone holds a car only until green)
        stop_dwell=float(rng.uniform(1.0, 2.0)) * (1.0 if arm.stop_sign or red_until <= 0 else 0.0),
        release_time=red_until,
    )


def spawn_cyclists(rng: np.random.Generator, cfg: SyntheticWorldConfig, layout: Layout) -> list[Agent]:
    cache: dict[int, Route] = {}
    agents = []
    arms = list(layout.arms.values())
    for _ in range(int(rng.integers(cfg.num_cyclists[0], cfg.num_cyclists[1] + 1))):
        arm = arms[int(rng.integers(len(arms)))]
        lane = arm.n_in - 1
        options = [m for m in (STRAIGHT, RIGHT) if m in arm.allowed[lane]] or sorted(arm.allowed[lane])
        maneuver = options[int(rng.integers(len(options)))]
        route = _route_for(layout, cache, arm, lane, maneuver)
        v_des = float(rng.uniform(3.0, 6.0))
        t_arr = float(rng.uniform(-4.0, 10.0))
        s_entry = route.stop_s - v_des * t_arr
        t_entry = 0.0
        if s_entry < 0.0:
            s_entry, t_entry = 0.0, -s_entry / v_des
        if s_entry >= route.length:
            s_entry = float(rng.uniform(0.0, route.length))
        agents.append(Agent(
            object_type="cyclist", route=route, length=1.8, width=0.7,
            lateral_offset=-(0.5 * layout.width - 0.5), speed_cap=_speed_cap(route, v_des, 1.5, 1.5),
            a_max=1.0, b_comf=1.5, headway=1.0, min_gap=1.0, interacts=False, s_entry=float(s_entry),
            t_entry=t_entry, v_entry=v_des, stop_s=math.nan, stop_dwell=0.0,
        ))
    return agents
