"""The road: one 4-way or T intersection, its lane graph, turn-only lanes, drivable areas and crosswalks.

Built in a local frame (the intersection's centre at the origin, arm 0 along +x, arms numbered
counter-clockwise); `Transform` takes it into the world frame.

* **Layout**: a 4-way or a T intersection (``t_intersection_probability``). Every arm is a straight
  two-way road with 1-3 incoming and 1-3 outgoing lanes (``lanes_per_approach``; the outgoing count
  equals the incoming one with ``symmetric_road_probability``), one lane width per scene
  (``lane_width``, 3.2-3.8 m), its own length (``approach_length``), cut into lane segments of
  ``segment_length``. Traffic drives on the right. The intersection box is a square that clears the
  widest road by ``corner_margin``.
* **Lane graph** (Argoverse 2 semantics): lanes are directed; ``left_neighbor``/``right_neighbor``
  link adjacent same-direction lanes of the same stretch (lane index 0 is the leftmost, next to the
  centre line); ``successors``/``predecessors`` chain the segments of a lane and link each approach
  lane's last segment to the connector lanes (``is_intersection=True``, cubic Bezier centrelines)
  that lead into the exit roads. Left/right boundaries are the centreline offset by half a lane
  width to the left/right *as seen when driving along the lane*.
* **Turn-only lanes**: each approach lane gets a set of allowed manoeuvres, a contiguous range of
  (left, straight, right) ordered from the leftmost lane to the rightmost, drawn uniformly from all
  such assignments covering the manoeuvres the layout offers (e.g. left-only | straight-only |
  straight+right). A lane allows a manoeuvre iff it has a connector of that kind: a left-only lane's
  only successors are left-turn connectors. `SyntheticWorld.lane_maneuvers` lists the sets.
* **Drivable areas**: one rectangle per arm (overlapping the box by 0.5 m) and the intersection box.
  **Crosswalks** (``crosswalk_probability`` per arm) are rectangles across an arm just outside the box.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from itertools import product
from typing import Any

import numpy as np

from scgan_zoo.scene import LaneSegment, Map
from scgan_zoo.sources.synthetic.config import LEFT, MANEUVERS, RIGHT, STRAIGHT, SyntheticWorldConfig

# Arm index offset of the exit arm for each manoeuvre (arms are numbered counter-clockwise).
_EXIT_ARM = {LEFT: 3, STRAIGHT: 2, RIGHT: 1}


class Transform:
    """Local intersection frame -> world frame (rotation, then translation)."""

    def __init__(self, rotation: float, offset: np.ndarray) -> None:
        c, s = math.cos(rotation), math.sin(rotation)
        self.r = np.array([[c, -s], [s, c]])
        self.offset = np.asarray(offset, dtype=np.float64)

    def points(self, p: np.ndarray) -> np.ndarray:
        return p @ self.r.T + self.offset


@dataclass
class Arm:
    k: int  # 0..3, counter-clockwise
    u: np.ndarray  # outward unit direction
    n: np.ndarray  # u rotated +90 deg; incoming lanes lie on +n (right-hand traffic)
    n_in: int
    n_out: int
    length: float
    breaks: np.ndarray  # segment boundaries along the arm, from the box edge outwards
    stop_sign: bool
    crosswalk: tuple[float, float] | None  # arm-coordinate range [s0, s1] of the crosswalk
    allowed: list[frozenset[str]] = field(default_factory=list)  # per incoming lane, left to right
    in_chain: list[list[int]] = field(default_factory=list)  # per incoming lane: ids, driving order
    out_chain: list[list[int]] = field(default_factory=list)  # per outgoing lane: ids, driving order

    def point(self, s: np.ndarray, lat: np.ndarray) -> np.ndarray:
        return np.asarray(s, dtype=np.float64)[..., None] * self.u + np.asarray(lat, dtype=np.float64)[..., None] * self.n


@dataclass
class Layout:
    kind: str
    width: float
    half: float  # half-size of the square intersection box
    speed_limit: float
    arms: dict[int, Arm]
    lanes: dict[int, LaneSegment]  # local frame
    lane_lengths: dict[int, float]
    connectors: dict[tuple[int, int, str], int]  # (arm, incoming lane, manoeuvre) -> connector id
    connector_exit: dict[int, tuple[int, int]]  # connector id -> (exit arm, exit lane)
    lane_maneuvers: dict[int, frozenset[str]]
    connector_turns: dict[int, str]
    stop_sign_lanes: set[int]
    drivable: list[np.ndarray]  # local frame
    crosswalks: list[np.ndarray]
    red_until: dict[int, float] = field(default_factory=dict)  # arm -> scene time (s) its red light turns green

    def to_map(self, tf: Transform) -> Map:
        lanes = {}
        for lid, ln in self.lanes.items():
            lanes[lid] = LaneSegment(
                id=lid,
                centerline=tf.points(ln.centerline),
                left_boundary=tf.points(ln.left_boundary),
                right_boundary=tf.points(ln.right_boundary),
                lane_type=ln.lane_type,
                is_intersection=ln.is_intersection,
                successors=list(ln.successors),
                predecessors=list(ln.predecessors),
                left_neighbor=ln.left_neighbor,
                right_neighbor=ln.right_neighbor,
            )
        return Map(
            lanes=lanes,
            drivable_areas=[tf.points(p) for p in self.drivable],
            crosswalks=[tf.points(p) for p in self.crosswalks],
        )


def _lane_patterns(offered: tuple[str, ...], n_lanes: int) -> list[tuple[frozenset[str], ...]]:
    """All left-to-right assignments of contiguous manoeuvre ranges that cover ``offered``.

    ``offered`` is ordered left, straight, right. Ranges never move back (lane i+1 starts and ends no
    earlier than lane i), leave no manoeuvre out, and span at most two manoeuvres when there are
    several lanes.
    """
    m = len(offered)
    intervals = [(a, b) for a in range(m) for b in range(a, m) if n_lanes == 1 or b - a <= 1]
    out = []
    for combo in product(intervals, repeat=n_lanes):
        if combo[0][0] != 0 or combo[-1][1] != m - 1:
            continue
        if any(c1[0] < c0[0] or c1[1] < c0[1] or c1[0] > c0[1] + 1 for c0, c1 in zip(combo, combo[1:], strict=False)):
            continue
        out.append(tuple(frozenset(offered[a : b + 1]) for a, b in combo))
    return out


def _new_lane(
    lanes: dict[int, LaneSegment], lengths: dict[int, float], centerline: np.ndarray, width: float, connector: bool
) -> int:
    step = np.diff(centerline, axis=0)
    seg = np.sqrt(step[:, 0] ** 2 + step[:, 1] ** 2)
    d = np.empty_like(centerline)  # central-difference tangents, one-sided at the ends
    d[0], d[-1] = step[0], step[-1]
    d[1:-1] = step[1:] + step[:-1]
    d /= np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2)[:, None]
    left = np.stack([-d[:, 1], d[:, 0]], axis=1) * (0.5 * width)
    lid = len(lanes) + 1
    lanes[lid] = LaneSegment(
        id=lid,
        centerline=centerline,
        left_boundary=centerline + left,
        right_boundary=centerline - left,
        is_intersection=connector,
    )
    lengths[lid] = float(seg.sum())
    return lid


def _line(p0: np.ndarray, p1: np.ndarray, spacing: float = 5.0) -> np.ndarray:
    n = max(2, math.ceil(math.dist(p0, p1) / spacing) + 1)
    t = (np.arange(n) / (n - 1))[:, None]
    return p0 + t * (p1 - p0)


def _bezier(p0: np.ndarray, d0: np.ndarray, p1: np.ndarray, d1: np.ndarray) -> np.ndarray:
    """Cubic Bezier from p0 (heading d0) to p1 (heading d1), control arms ~ a circular arc."""
    det = d0[0] * -d1[1] + d1[0] * d0[1]  # solve p0 + a d0 = p1 - b d1
    chord = float(np.linalg.norm(p1 - p0))
    if abs(det) < 1e-6:
        a = b = chord / 3.0
    else:
        r = p1 - p0
        a = (r[0] * -d1[1] + d1[0] * r[1]) / det
        b = (d0[0] * r[1] - d0[1] * r[0]) / det
        a, b = 0.5523 * max(a, 0.1 * chord), 0.5523 * max(b, 0.1 * chord)
    n = max(8, math.ceil(chord / 1.0) + 1)
    t = np.linspace(0.0, 1.0, n)[:, None]
    c0, c1 = p0 + a * d0, p1 - b * d1
    return (1 - t) ** 3 * p0 + 3 * (1 - t) ** 2 * t * c0 + 3 * (1 - t) * t**2 * c1 + t**3 * p1


def build_layout(rng: np.random.Generator, cfg: SyntheticWorldConfig) -> Layout:
    """A random 4-way or T intersection: arms, straight lane segments, turn lanes and connectors, areas."""
    is_t = bool(rng.random() < cfg.t_intersection_probability)
    missing = int(rng.integers(4)) if is_t else -1
    width = float(rng.uniform(*cfg.lane_width))
    margin = float(rng.uniform(*cfg.corner_margin))
    speed_limit = float(rng.uniform(*cfg.speed_limit))
    arms = _draw_arms(rng, cfg, missing)
    half = max(max(a.n_in, a.n_out) for a in arms.values()) * width + margin
    lanes: dict[int, LaneSegment] = {}
    lengths: dict[int, float] = {}
    _add_straight_lanes(arms, half, width, lanes, lengths)
    turns = _add_connectors(rng, arms, half, width, lanes, lengths)
    drivable, crosswalks = _areas(arms, half, width)
    red_until = {}
    if cfg.red_light_probability > 0:  # drawn last and only when on: the rest of the layout is the same either way
        for k in sorted(arms):
            if rng.random() < cfg.red_light_probability:
                red_until[k] = float(rng.uniform(*cfg.red_until))
    return Layout(
        kind="T" if is_t else "4-way", width=width, half=half, speed_limit=speed_limit, arms=arms, lanes=lanes,
        lane_lengths=lengths, **turns, drivable=drivable, crosswalks=crosswalks, red_until=red_until,
    )


def _draw_arms(rng: np.random.Generator, cfg: SyntheticWorldConfig, missing: int) -> dict[int, Arm]:
    """The four arms' lane counts, lengths, segment breaks, stop signs and crosswalks (arm ``missing``, of a T,
    is drawn too, to keep the random stream, and dropped)."""
    lo, hi = cfg.lanes_per_approach
    arms: dict[int, Arm] = {}
    for k in range(4):
        n_in = int(rng.integers(lo, hi + 1))
        n_out = n_in if rng.random() < cfg.symmetric_road_probability else int(rng.integers(lo, hi + 1))
        length = float(rng.uniform(*cfg.approach_length))
        stop = bool(rng.random() < cfg.stop_sign_probability)
        has_cw = bool(rng.random() < cfg.crosswalk_probability)
        cw_width = float(rng.uniform(*cfg.crosswalk_width))
        cuts = [0.0]
        while length - cuts[-1] > cfg.segment_length[1]:
            cuts.append(cuts[-1] + float(rng.uniform(*cfg.segment_length)))
        if length - cuts[-1] < 5.0 and len(cuts) > 1:
            cuts.pop()
        if k == missing:
            continue
        ang = k * math.pi / 2
        u = np.array([math.cos(ang), math.sin(ang)])
        arms[k] = Arm(k, u, np.array([-u[1], u[0]]), n_in, n_out, length, np.array(cuts + [length]), stop,
                       (0.5, 0.5 + cw_width) if has_cw else None)
    return arms


def _add_straight_lanes(
    arms: dict[int, Arm], half: float, width: float, lanes: dict[int, LaneSegment], lengths: dict[int, float]
) -> None:
    """The arms' straight lane segments with their neighbours and successor chains (into ``lanes``)."""
    for arm in arms.values():
        s = half + arm.breaks
        in_ids = [[_new_lane(lanes, lengths, _line(arm.point(s[c + 1], (i + 0.5) * width),
                                                   arm.point(s[c], (i + 0.5) * width)), width, False)
                   for c in range(len(s) - 1)] for i in range(arm.n_in)]
        out_ids = [[_new_lane(lanes, lengths, _line(arm.point(s[c], -(j + 0.5) * width),
                                                    arm.point(s[c + 1], -(j + 0.5) * width)), width, False)
                    for c in range(len(s) - 1)] for j in range(arm.n_out)]
        for rows in (in_ids, out_ids):  # rows[lane index][segment index along s]
            for i, row in enumerate(rows):
                for c, lid in enumerate(row):
                    if i > 0:
                        lanes[lid].left_neighbor = rows[i - 1][c]
                    if i + 1 < len(rows):
                        lanes[lid].right_neighbor = rows[i + 1][c]
        arm.in_chain = [row[::-1] for row in in_ids]  # incoming lanes drive towards the box
        arm.out_chain = out_ids
        for chain in arm.in_chain + arm.out_chain:
            for a, b in zip(chain, chain[1:], strict=False):
                lanes[a].successors.append(b)
                lanes[b].predecessors.append(a)


def _add_connectors(
    rng: np.random.Generator, arms: dict[int, Arm], half: float, width: float, lanes: dict[int, LaneSegment],
    lengths: dict[int, float],
) -> dict[str, Any]:
    """Turn-lane assignment per approach and the connector lanes across the box (into ``lanes``); returns
    the `Layout` fields that describe them."""
    connectors: dict[tuple[int, int, str], int] = {}
    connector_exit: dict[int, tuple[int, int]] = {}
    lane_maneuvers: dict[int, frozenset[str]] = {}
    connector_turns: dict[int, str] = {}
    stop_sign_lanes: set[int] = set()
    for arm in arms.values():
        offered = tuple(m for m in MANEUVERS if (arm.k + _EXIT_ARM[m]) % 4 in arms)
        patterns = _lane_patterns(offered, arm.n_in)
        arm.allowed = list(patterns[int(rng.integers(len(patterns)))])
        for m in offered:
            users = [i for i in range(arm.n_in) if m in arm.allowed[i]]
            exit_arm = arms[(arm.k + _EXIT_ARM[m]) % 4]
            for rank, i in enumerate(users):
                if m == STRAIGHT:
                    j = min(i, exit_arm.n_out - 1)
                elif m == LEFT:
                    j = min(rank, exit_arm.n_out - 1)
                else:
                    j = exit_arm.n_out - 1 - min(len(users) - 1 - rank, exit_arm.n_out - 1)
                p0 = arm.point(half, (i + 0.5) * width)
                p1 = exit_arm.point(half, -(j + 0.5) * width)
                cid = _new_lane(lanes, lengths, _bezier(p0, -arm.u, p1, exit_arm.u), width, True)
                first, last = exit_arm.out_chain[j][0], arm.in_chain[i][-1]
                lanes[last].successors.append(cid)
                lanes[cid].predecessors.append(last)
                lanes[cid].successors.append(first)
                lanes[first].predecessors.append(cid)
                connectors[(arm.k, i, m)] = cid
                connector_exit[cid] = (exit_arm.k, j)
                connector_turns[cid] = m
        for i, chain in enumerate(arm.in_chain):
            for lid in chain:
                lane_maneuvers[lid] = arm.allowed[i]
            if arm.stop_sign:
                stop_sign_lanes.add(chain[-1])

    return {"connectors": connectors, "connector_exit": connector_exit, "lane_maneuvers": lane_maneuvers,
            "connector_turns": connector_turns, "stop_sign_lanes": stop_sign_lanes}


def _areas(arms: dict[int, Arm], half: float, width: float) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """The drivable areas (the box and each arm's road) and the crosswalks, as polygons."""
    box = np.array([[-half, -half], [half, -half], [half, half], [-half, half]])
    drivable = [box]
    crosswalks = []
    for arm in arms.values():
        s0, s1 = half - 0.5, half + arm.length
        lat_lo, lat_hi = -arm.n_out * width, arm.n_in * width
        drivable.append(arm.point(np.array([s0, s1, s1, s0]), np.array([lat_lo, lat_lo, lat_hi, lat_hi])))
        if arm.crosswalk is not None:
            c0, c1 = half + arm.crosswalk[0], half + arm.crosswalk[1]
            crosswalks.append(arm.point(np.array([c0, c1, c1, c0]), np.array([lat_lo, lat_lo, lat_hi, lat_hi])))
    return drivable, crosswalks
