"""Who drives where, and how: the vehicles, buses and cyclists, each with its manoeuvre, route and driver.

* **Vehicles** (and ``bus_probability`` buses) pick an approach lane, a manoeuvre that lane allows
  (``maneuver_weights``) and the exit lane of that connector; they follow the centrelines approach ->
  connector -> exit (a `Route`, resampled every `GRID` metres) with a small constant lateral offset.
  Each has its own size, desired speed (``desired_speed_factor`` x the scene's ``speed_limit``; buses
  slower), comfort limits (``lateral_accel``, a braking comfort) and IDM parameters (maximum
  acceleration, headway, minimum gap), and a per-route speed cap: the desired speed, limited on curves to
  ``sqrt(a_lat / curvature)`` and back-propagated with the comfortable deceleration, so vehicles slow
  down *before* turns. A vehicle on an approach with a stop sign (``stop_sign_probability``) stops at the
  line for 1-2 s, unless it starts too close to stop comfortably. With ``red_light_probability`` (0: off;
  0.5 by default) an arm may have a red light that turns green at a time drawn from ``red_until``: its vehicles stop at
  the line (same rule) and queue behind each other until then, and go at green (after their dwell too where
  the arm also has a stop sign).
* **Lane changes** (``lane_change_probability``, 0: off): a vehicle on a multi-lane approach may change
  once into an adjacent same-direction lane before the intersection, taking a manoeuvre that lane allows
  (a mandatory change where its own lane does not allow it), over ``lane_change_duration`` seconds at its
  desired speed (`draw_vehicle`; the route's path and lane ids record the move, `_changed_route`).
* **Critical gaps** (``yield_to_oncoming``, False: off): each vehicle draws the least gap to oncoming traffic
  it accepts to turn left (``critical_gap``); the simulation uses it.
* **Arrival times**: each vehicle is given a target arrival time at its stop line drawn from
  ``arrival_window`` (seconds of scene time) and is placed (or made to enter) accordingly (see the
  package's "Scene-compliance cases").
* **Cyclists** (context actors, never prediction targets) ride the right edge of a rightmost lane
  straight through or turning right, ignored by the car follower.

How they then move is `scgan_zoo.sources.synthetic.simulation`'s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from scgan_zoo.sources.synthetic.config import MANEUVERS, RIGHT, STRAIGHT, SyntheticWorldConfig
from scgan_zoo.sources.synthetic.layout import Arm, Layout

GRID = 0.5  # metres between samples of a route's resampled path


@dataclass(frozen=True)
class LaneChange:
    """One lane change on an approach: from incoming lane ``from_lane`` of its arm into the adjacent ``to_lane``
    (lane indices, 0 the leftmost), its lateral move over the route's arc lengths ``start`` .. ``start + length``
    (metres; the target lane's route's when drawn, the route's own in `Route.change`)."""

    from_lane: int
    to_lane: int
    start: float
    length: float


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
    change: LaneChange | None = None  # its lane change (route arc lengths), None: it keeps its lane
    # During a lane change the vehicle is in two lanes: every segment of the lane it leaves and of the lane it
    # joins (approach) -> route arc length where that segment starts, and per sample the other lane's id (0: none).
    side_lanes: dict[int, float] = field(default_factory=dict)
    lane_beside: np.ndarray | None = None  # [G]


def _route(layout: Layout, lane_ids: list[int], stop_lane: int) -> Route:
    pts = [layout.lanes[lane_ids[0]].centerline]
    pts += [layout.lanes[lid].centerline[1:] for lid in lane_ids[1:]]
    p = np.concatenate(pts, axis=0)
    starts = np.concatenate([[0.0], np.cumsum([layout.lane_lengths[lid] for lid in lane_ids])])
    route, g = _resampled(p)
    lane_idx = np.minimum(np.searchsorted(starts, g, side="right") - 1, len(lane_ids) - 1)
    return Route(
        lane_ids=list(lane_ids),
        lane_start={lid: float(starts[i]) for i, lid in enumerate(lane_ids)},
        lane_at=np.asarray(lane_ids)[lane_idx],
        stop_s=float(starts[lane_ids.index(stop_lane) + 1]),
        **route,
    )


def _resampled(p: np.ndarray) -> tuple[dict[str, Any], np.ndarray]:
    """A polyline ``p`` [P, 2] resampled every `GRID` metres of its arc length: the `Route` fields ``length``,
    ``xy``, ``heading`` and ``curvature``, and the samples' arc lengths [G]."""
    step = np.diff(p, axis=0)
    cum = np.concatenate([[0.0], np.cumsum(np.sqrt(step[:, 0] ** 2 + step[:, 1] ** 2))])
    g = np.arange(0.0, cum[-1] + GRID, GRID)
    xy = np.stack([np.interp(g, cum, p[:, 0]), np.interp(g, cum, p[:, 1])], axis=1)
    d = np.empty_like(xy)
    d[1:-1] = xy[2:] - xy[:-2]
    d[0], d[-1] = xy[1] - xy[0], xy[-1] - xy[-2]
    heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    dh = np.diff(heading) / GRID
    kappa = np.concatenate([dh[:1], 0.5 * (dh[1:] + dh[:-1]), dh[-1:]])
    kappa = np.convolve(np.pad(kappa, 2, mode="edge"), np.ones(5) / 5, mode="valid")  # polyline kinks
    return {"length": float(cum[-1]), "xy": xy, "heading": heading, "curvature": kappa}, g


def _changed_route(layout: Layout, cache: dict[int, Route], arm: Arm, change: LaneChange, maneuver: str) -> Route:
    """The route of a vehicle that starts on incoming lane ``change.from_lane`` of ``arm`` and moves over into the
    adjacent ``change.to_lane``, from whose end it takes ``maneuver``'s connector.

    The path blends the two lanes' centrelines with a half-cosine step over the target route's arc lengths
    ``change.start`` .. ``change.start + change.length`` (the lane it leaves followed at the same fraction of its
    length, which is the same point beside it on a straight arm). Its lane ids record the change: the segments of
    the lane it leaves up to the one where its centre crosses between the lanes (the middle of the move), then
    the neighbour segment beside that one and the rest of the target lane's route, so each step of them is a
    successor or a ``left_neighbor``/``right_neighbor``.
    """
    base = _route_for(layout, cache, arm, change.to_lane, maneuver)
    own = arm.in_chain[change.from_lane]
    p_own = np.concatenate([layout.lanes[own[0]].centerline] + [layout.lanes[lid].centerline[1:] for lid in own[1:]])
    step = np.diff(p_own, axis=0)
    cum_own = np.concatenate([[0.0], np.cumsum(np.sqrt(step[:, 0] ** 2 + step[:, 1] ** 2))])
    scale = cum_own[-1] / base.stop_s  # own-lane arc length per target-lane arc length on the approach
    g = np.arange(len(base.xy)) * GRID  # the target route's arc length at its samples
    u = np.minimum(g * scale, cum_own[-1])
    beside = np.stack([np.interp(u, cum_own, p_own[:, 0]), np.interp(u, cum_own, p_own[:, 1])], axis=1)
    x = np.clip((g - change.start) / change.length, 0.0, 1.0)
    blend = (0.5 - 0.5 * np.cos(math.pi * x))[:, None]  # 0: on the lane it leaves, 1: on the target lane
    p = np.where(g[:, None] <= base.stop_s, (1.0 - blend) * beside + blend * base.xy, base.xy)
    route, g_new = _resampled(p)
    step = np.diff(p, axis=0)
    cum = np.concatenate([[0.0], np.cumsum(np.sqrt(step[:, 0] ** 2 + step[:, 1] ** 2))])  # new arc at the old g

    def arc(g_old: float) -> float:
        return float(np.interp(g_old, g, cum))

    own_starts = np.concatenate([[0.0], np.cumsum([layout.lane_lengths[lid] for lid in own])])[:-1] / scale
    mid = change.start + 0.5 * change.length
    k = int(np.searchsorted(own_starts, mid, side="right")) - 1  # the segment index where it crosses over
    target = arm.in_chain[change.to_lane]
    lane_ids = own[: k + 1] + base.lane_ids[k:]
    lane_start = {lid: arc(own_starts[c]) for c, lid in enumerate(own[: k + 1])}
    lane_start.update({lid: arc(base.lane_start[lid]) for lid in base.lane_ids[k:]})
    g_at = np.interp(g_new, cum, g)  # the new samples' target-route arc lengths
    seg_own = np.minimum(np.searchsorted(own_starts, g_at, side="right") - 1, len(own) - 1)
    base_at = base.lane_at[np.minimum(np.rint(g_at / GRID).astype(np.int64), len(base.lane_at) - 1)]
    crossed = g_at >= mid
    lane_at = np.where(crossed, base_at, np.asarray(own)[seg_own])
    in_move = (g_at >= change.start) & (g_at < change.start + change.length)
    lane_beside = np.where(in_move, np.where(crossed, np.asarray(own)[seg_own], np.asarray(target)[seg_own]), 0)
    return Route(
        lane_ids=lane_ids, lane_start=lane_start, lane_at=lane_at, stop_s=arc(base.stop_s),
        change=replace(change, start=arc(change.start), length=arc(change.start + change.length) - arc(change.start)),
        side_lanes={lid: arc(own_starts[c]) for c, lid in enumerate(own)} | {lid: arc(base.lane_start[lid])
                                                                            for lid in target},
        lane_beside=lane_beside.astype(np.int64), **route,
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
    critical_gap: float = math.nan  # s: the least gap to oncoming traffic it accepts to turn left (nan: no yielding)
    lane_change: LaneChange | None = None  # as drawn (`Route.change` has it in the route's arc lengths)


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


DRAW = "draw"
"""`draw_vehicle`'s ``lane_change`` default: the lane change is drawn (when the world has them)."""
LANE_CHANGE_MARGIN = 10.0  # metres before the stop line by which a lane change is done (clear of the crosswalk)
_MIN_CHANGE_LENGTH = 10.0  # metres: the shortest lateral move


def stop_position(route: Route, length: float) -> float:
    """Where a vehicle of ``length`` (m) stops on ``route``: its centre's arc length, half its length and 0.5 m
    short of the stop line."""
    return route.stop_s - 0.5 * length - 0.5


def draw_vehicle(rng: np.random.Generator, cfg: SyntheticWorldConfig, layout: Layout, cache: dict[int, Route],
                 arm: Arm, lane: int, maneuver: str | None = None, bus: bool | None = None,
                 lane_change: LaneChange | None | str = DRAW) -> Agent:
    """A vehicle on incoming lane ``lane`` of ``arm`` with every choice of its own drawn: the manoeuvre, the
    type, its size and driver parameters, its entry, and (options) its lane change and critical gap.
    ``maneuver`` / ``bus`` / ``lane_change`` (a `LaneChange`, or None: none) given: those instead (their draws
    are still made), as the oracle (`scgan_zoo.sources.synthetic.oracle`) draws what a vehicle's past leaves
    open; a new random choice of a vehicle belongs here, so that the oracle draws it too.

    With ``lane_change_probability`` (0: off, nothing drawn) a vehicle on a multi-lane approach changes once,
    with that probability, into an adjacent lane (left or right, each with probability 1/2 where both exist)
    and takes a manoeuvre that lane allows (``maneuver_weights``): a discretionary change where its own lane
    allows that manoeuvre too, a mandatory one where it does not. Its lateral move lasts
    ``lane_change_duration`` seconds at its desired speed (at least 10 m, within the approach) and starts at a
    uniform point of the approach, so that it ends `LANE_CHANGE_MARGIN` before the stop line. A drawn change
    into a lane that does not allow a given ``maneuver`` is dropped. With ``yield_to_oncoming`` each vehicle
    draws its ``critical_gap`` (`scgan_zoo.sources.synthetic.simulation` says who uses it)."""
    weights = dict(zip(MANEUVERS, cfg.maneuver_weights, strict=True))
    options = [m for m in MANEUVERS if m in arm.allowed[lane]]
    drawn = _pick(rng, options, [weights[m] for m in options])
    drawn_bus = bool(rng.random() < cfg.bus_probability)
    bus = drawn_bus if bus is None else bus
    if bus:
        length, width, a_lat = rng.uniform(11.0, 13.0), rng.uniform(2.5, 2.6), rng.uniform(1.0, 1.5)
        v_des, a_max = layout.speed_limit * rng.uniform(0.7, 0.9), rng.uniform(0.8, 1.2)
    else:
        length, width, a_lat = rng.uniform(4.0, 5.2), rng.uniform(1.75, 2.05), rng.uniform(*cfg.lateral_accel)
        v_des, a_max = layout.speed_limit * rng.uniform(*cfg.desired_speed_factor), rng.uniform(1.2, 2.5)
    b_comf = float(rng.uniform(1.5, 2.5))
    t_arr = float(rng.uniform(*cfg.arrival_window))
    v_entry = float(v_des * rng.uniform(0.8, 1.0))
    lateral_offset = float(rng.uniform(-0.15, 0.15))
    headway, min_gap = float(rng.uniform(1.0, 1.8)), float(rng.uniform(1.5, 3.0))
    dwell = float(rng.uniform(1.0, 2.0))
    change = None
    if cfg.lane_change_probability > 0:  # drawn only when on: the world without them keeps its random stream
        change, drawn_change = _draw_lane_change(rng, cfg, layout, arm, lane, float(v_des), weights, lane_change)
        if change is not None:
            drawn = drawn_change
    critical_gap = float(rng.uniform(*cfg.critical_gap)) if cfg.yield_to_oncoming else math.nan
    if maneuver is not None:
        if change is not None and maneuver not in arm.allowed[change.to_lane]:
            change = None
        drawn = maneuver
    if change is None:
        route = _route_for(layout, cache, arm, lane, drawn)
    else:
        route = _changed_route(layout, cache, arm, change, drawn)
    cap = _speed_cap(route, float(v_des), float(a_lat), b_comf)
    s_entry = route.stop_s - v_entry * t_arr
    t_entry = 0.0
    if s_entry < 0.0:
        s_entry, t_entry = 0.0, -s_entry / v_entry
    stop_at = stop_position(route, float(length))
    # A vehicle that starts too close to the line to stop comfortably rolls through (a stop sign or a red light).
    red_until = layout.red_until.get(arm.k, 0.0)
    stop = (arm.stop_sign or red_until > 0) and stop_at - s_entry > v_entry**2 / (2 * b_comf)
    return Agent(
        object_type="bus" if bus else "vehicle", route=route, length=float(length), width=float(width),
        lateral_offset=lateral_offset, speed_cap=cap, a_max=float(a_max), b_comf=b_comf,
        headway=headway, min_gap=min_gap, interacts=True,
        s_entry=float(s_entry), t_entry=t_entry, v_entry=v_entry,
        stop_s=stop_at if stop else math.nan,
        # (drawn in any case, to keep the random stream; a red light alone holds a car only until green)
        stop_dwell=dwell * (1.0 if arm.stop_sign or red_until <= 0 else 0.0),
        release_time=red_until, critical_gap=critical_gap, lane_change=change,
    )


def _options_and_weights(arm: Arm, lane: int, weights: dict[str, float]) -> tuple[list[str], list[float]]:
    options = [m for m in MANEUVERS if m in arm.allowed[lane]]
    return options, [weights[m] for m in options]


def _draw_lane_change(rng: np.random.Generator, cfg: SyntheticWorldConfig, layout: Layout, arm: Arm, lane: int,
                      v_des: float, weights: dict[str, float], pinned: LaneChange | None | str,
                      ) -> tuple[LaneChange | None, str]:
    """A vehicle's lane change (None: it keeps its lane) and the manoeuvre it then takes (`draw_vehicle`); the
    same five draws whatever comes of them. ``pinned`` (a `LaneChange` or None, not `DRAW`): that change instead,
    with the manoeuvre drawn among those its target lane allows."""
    changes = bool(rng.random() < cfg.lane_change_probability)
    side = int(rng.integers(2))
    duration = float(rng.uniform(*cfg.lane_change_duration))
    where = float(rng.random())
    neighbours = [j for j in (lane - 1, lane + 1) if 0 <= j < arm.n_in]
    change = None
    if pinned != DRAW:
        change = pinned
    elif changes and neighbours:
        to_lane = neighbours[side % len(neighbours)]
        approach = float(sum(layout.lane_lengths[lid] for lid in arm.in_chain[to_lane]))
        room = approach - LANE_CHANGE_MARGIN
        if room >= _MIN_CHANGE_LENGTH:
            length = min(max(duration * v_des, _MIN_CHANGE_LENGTH), room)
            change = LaneChange(lane, to_lane, where * (room - length), length)
    target = change.to_lane if change is not None else (neighbours[side % len(neighbours)] if neighbours else lane)
    return change, _pick(rng, *_options_and_weights(arm, target, weights))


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
