"""The road: one 4-way or T intersection, its lane graph, turn-only lanes, drivable areas and crosswalks.

Built in a local frame (the intersection's centre at the origin, arm 0 along +x, arms numbered
counter-clockwise); `Transform` takes it into the world frame.

* **Layout**: a 4-way or a T intersection (``t_intersection_probability``). Every arm is a two-way road
  with 1-3 incoming and 1-3 outgoing lanes (``lanes_per_approach``; the outgoing count
  equals the incoming one with ``symmetric_road_probability``), one lane width per scene
  (``lane_width``, 3.2-3.8 m), its own length (``approach_length``), cut into lane segments of
  ``segment_length``. Traffic drives on the right. By default every arm is straight, at a multiple of
  90 degrees, and the intersection box is a square that clears the widest road by ``corner_margin``.
* **Road geometry** (options, on by default since world version 3; `Arm` has the arm coordinates): with ``arm_angle_jitter``
  each arm's direction is drawn within +-jitter degrees of its multiple of 90 (under 22.5, so arms keep
  their order, over 45 degrees apart, and a straight stays within 45 degrees of straight, a turn beyond);
  an arm's mouth (where its lanes meet the connectors) moves out, 0.25 m at a time, until every two roads
  are ``corner_margin`` apart, and the box is the polygon through the arms' mouths joined by straight kerbs,
  filled out by the connector lanes that bulge past a kerb. With ``curved_arm_probability`` an arm's road
  bends, ``arm_bend_offset`` metres beyond its mouth (past its crosswalk), at a constant curvature drawn
  from ``arm_curvature`` to the left or right, for at most 60 degrees (`MAX_ARM_BEND`), then runs
  straight on; its lanes are concentric arcs of it (polylines of chords at most 1 m along the centre line,
  boundaries exactly half a lane width out), so neighbours stay parallel. A bend that would come within two
  sidewalks (3 m each) of another road is halved, up to 4 times, then dropped. Their draws come after the
  rest of the layout (all but the red lights, drawn last) and only when on: off, the world is the one without
  them bit for bit; on, a seed keeps its lane counts, turn lanes, stop signs and crosswalks.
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
* **Drivable areas**: one polygon per arm's road (a rectangle when straight; overlapping the box by 0.5 m)
  and the intersection box. **Crosswalks** (``crosswalk_probability`` per arm) are rectangles across an arm
  just outside the box (on its straight stretch before any bend). The manoeuvre of a connector is that of its
  exit arm (the next arm counter-clockwise: right; the one after: straight; then left).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from itertools import combinations, product
from typing import Any

import numpy as np
import shapely
from shapely.geometry import Polygon

from scgan_zoo.scene import LaneSegment, Map
from scgan_zoo.sources.synthetic.config import (
    LEFT,
    MANEUVERS,
    MAX_ARM_BEND,
    RIGHT,
    STRAIGHT,
    SyntheticWorldConfig,
)

# Arm index offset of the exit arm for each manoeuvre (arms are numbered counter-clockwise).
_EXIT_ARM = {LEFT: 3, STRAIGHT: 2, RIGHT: 1}
_SIDEWALK = 3.0  # metres beside a road that another road's bend keeps clear of (the pedestrians walk 1.5-3 m out)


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
    """One arm in arm coordinates: ``s`` along its reference line (the centre line between its incoming and
    outgoing lanes) from the intersection's centre outwards, ``lat`` across it (positive: the incoming side).

    Straight (``kappa`` 0) the reference line is the ray ``s u``. Bent, it runs straight to ``bend``, then along a
    circular arc of signed curvature ``kappa`` (> 0: turning towards ``n``, counter-clockwise) for ``bend_length``
    metres, then straight on; points at ``lat`` lie on its normal (concentric arcs), so lanes stay parallel.
    """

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
    start: float = 0.0  # s of the arm's mouth (the box edge, where its lanes end and connectors start)
    kappa: float = 0.0  # signed curvature of its bend, 1/m (0: straight)
    bend: float = math.inf  # s where the bend starts
    bend_length: float = 0.0  # metres of reference line along the bend

    @property
    def end(self) -> float:
        """s of the arm's far end."""
        return self.start + self.length

    def point(self, s: np.ndarray, lat: np.ndarray) -> np.ndarray:
        """``[..., 2]`` points at arm coordinates ``s``, ``lat`` (broadcast)."""
        if self.kappa == 0.0:
            s_, lat_ = np.asarray(s, dtype=np.float64)[..., None], np.asarray(lat, dtype=np.float64)[..., None]
            return s_ * self.u + lat_ * self.n
        s = np.asarray(s, dtype=np.float64)
        lat = np.asarray(lat, dtype=np.float64)[..., None]
        phi = self.kappa * np.clip(s - self.bend, 0.0, self.bend_length)
        after = np.maximum(s - self.bend - self.bend_length, 0.0)[..., None]
        c, sn = np.cos(phi)[..., None], np.sin(phi)[..., None]
        tangent, normal = c * self.u + sn * self.n, c * self.n - sn * self.u
        lead = np.minimum(s, self.bend)[..., None]
        centre = lead * self.u + (sn / self.kappa) * self.u + ((1.0 - c) / self.kappa) * self.n + after * tangent
        return centre + lat * normal

    def samples(self, s0: float, s1: float, spacing: float = 5.0, arc_spacing: float = 1.0) -> np.ndarray:
        """Increasing arm coordinates from ``s0`` to ``s1``: every ``spacing`` metres on straight stretches,
        every ``arc_spacing`` along the bend (chords within 7 mm of the arc on the sharpest lane), with the bend's
        ends and the segment breaks as samples, so that a lane segment's samples are the road outline's there
        (their boundaries and the outline share vertices)."""
        inner = [self.bend, self.bend + self.bend_length, *(self.start + self.breaks)]
        cuts = [s0]
        for b in sorted(inner):  # (a bend may end at the arm's end or a break: no zero-length steps)
            if cuts[-1] + 1e-6 < b < s1 - 1e-6:
                cuts.append(b)
        cuts.append(s1)
        out = [np.array([s0])]
        for a, b in zip(cuts, cuts[1:], strict=False):
            on_arc = self.kappa != 0.0 and self.bend <= a and b <= self.bend + self.bend_length
            n = max(2, math.ceil((b - a) / (arc_spacing if on_arc else spacing)) + 1)
            out.append(a + (b - a) * np.arange(1, n) / (n - 1))
        return np.concatenate(out)

    def outline(self, s0: float, s1: float, lat_lo: float, lat_hi: float) -> np.ndarray:
        """``[N, 2]`` polygon of the band ``s0 <= s <= s1``, ``lat_lo <= lat <= lat_hi`` (a rectangle when straight)."""
        if self.kappa == 0.0:
            return self.point(np.array([s0, s1, s1, s0]), np.array([lat_lo, lat_lo, lat_hi, lat_hi]))
        ss = self.samples(s0, s1)
        return np.concatenate([self.point(ss, lat_lo), self.point(ss[::-1], lat_hi)])

    def line(self, s_from: float, s_to: float, lat: float) -> np.ndarray:
        """``[N, 2]`` polyline at ``lat`` from ``s_from`` to ``s_to`` (either way): the arm's lane centrelines."""
        if self.kappa == 0.0:
            return _line(self.point(s_from, lat), self.point(s_to, lat))
        ss = self.samples(min(s_from, s_to), max(s_from, s_to))
        return self.point(ss if s_from < s_to else ss[::-1], lat)


@dataclass
class Layout:
    kind: str
    width: float
    half: float  # half-size of the square intersection box (angled arms: no mouth is nearer the centre)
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
    lanes: dict[int, LaneSegment], lengths: dict[int, float], centerline: np.ndarray, width: float, connector: bool,
    boundaries: tuple[np.ndarray, np.ndarray] | None = None,
) -> int:
    """Add a lane (id: the next integer); its boundaries are ``boundaries`` (left, right) if given, else the
    centreline offset by half ``width`` along the normals of its central-difference tangents."""
    step = np.diff(centerline, axis=0)
    seg = np.sqrt(step[:, 0] ** 2 + step[:, 1] ** 2)
    if boundaries is None:
        d = np.empty_like(centerline)  # central-difference tangents, one-sided at the ends
        d[0], d[-1] = step[0], step[-1]
        d[1:-1] = step[1:] + step[:-1]
        d /= np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2)[:, None]
        left = np.stack([-d[:, 1], d[:, 0]], axis=1) * (0.5 * width)
        boundaries = (centerline + left, centerline - left)
    lid = len(lanes) + 1
    lanes[lid] = LaneSegment(
        id=lid,
        centerline=centerline,
        left_boundary=boundaries[0],
        right_boundary=boundaries[1],
        is_intersection=connector,
    )
    lengths[lid] = float(seg.sum())
    return lid


def _arm_lane(lanes: dict[int, LaneSegment], lengths: dict[int, float], arm: Arm, s_from: float, s_to: float,
              lat: float, width: float) -> int:
    """Add the lane segment of ``arm`` at ``lat`` driven from ``s_from`` to ``s_to``. Along a bend its boundaries
    are the arm's own lines at ``lat`` +- half ``width`` (the same samples: exact, and shared with the neighbour
    lanes and the road's outline); straight, the centreline's offsets (the same lines)."""
    centerline = arm.line(s_from, s_to, lat)
    boundaries = None
    if arm.kappa != 0.0:
        left = 0.5 * width if s_to > s_from else -0.5 * width  # driving outwards, +lat is on the left
        boundaries = (arm.line(s_from, s_to, lat + left), arm.line(s_from, s_to, lat - left))
    return _new_lane(lanes, lengths, centerline, width, False, boundaries)


def _line(p0: np.ndarray, p1: np.ndarray, spacing: float = 5.0) -> np.ndarray:
    n = max(2, math.ceil(math.dist(p0, p1) / spacing) + 1)
    t = (np.arange(n) / (n - 1))[:, None]
    return p0 + t * (p1 - p0)


def _bezier(p0: np.ndarray, d0: np.ndarray, p1: np.ndarray, d1: np.ndarray, straight: bool = False) -> np.ndarray:
    """Cubic Bezier from p0 (heading d0) to p1 (heading d1), control arms ~ a circular arc for a turn, a third of
    the chord each for a ``straight`` (whose headings, between angled arms, may differ by up to 45 degrees: their
    tangents meet far away or behind, which would throw the arc's arms out)."""
    det = d0[0] * -d1[1] + d1[0] * d0[1]  # solve p0 + a d0 = p1 - b d1
    chord = float(np.linalg.norm(p1 - p0))
    if straight or abs(det) < 1e-6:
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
    """A random 4-way or T intersection: arms, their lane segments, turn lanes and connectors, areas.

    The draws come in a fixed order: the arms' lanes, lengths, stop signs and crosswalks, the turn lanes, then,
    each only when its option is on, the arms' angles, their bends and the red lights; so an option left off draws
    nothing, and one turned on keeps the lanes, turns and signs drawn before it (red lights, drawn last, keep the
    whole road)."""
    is_t = bool(rng.random() < cfg.t_intersection_probability)
    missing = int(rng.integers(4)) if is_t else -1
    width = float(rng.uniform(*cfg.lane_width))
    margin = float(rng.uniform(*cfg.corner_margin))
    speed_limit = float(rng.uniform(*cfg.speed_limit))
    arms = _draw_arms(rng, cfg, missing)
    half = max(max(a.n_in, a.n_out) for a in arms.values()) * width + margin
    for arm in arms.values():
        offered = tuple(m for m in MANEUVERS if (arm.k + _EXIT_ARM[m]) % 4 in arms)
        patterns = _lane_patterns(offered, arm.n_in)
        arm.allowed = list(patterns[int(rng.integers(len(patterns)))])
        arm.start = half
    if cfg.arm_angle_jitter > 0:
        _jitter_arms(rng, cfg.arm_angle_jitter, arms, width, margin)
    if cfg.curved_arm_probability > 0:
        _bend_arms(rng, cfg, arms, width)
    red_until = {}
    if cfg.red_light_probability > 0:  # drawn last and only when on: the rest of the layout is the same either way
        for k in sorted(arms):
            if rng.random() < cfg.red_light_probability:
                red_until[k] = float(rng.uniform(*cfg.red_until))
    lanes: dict[int, LaneSegment] = {}
    lengths: dict[int, float] = {}
    _add_straight_lanes(arms, width, lanes, lengths)
    turns = _add_connectors(arms, width, lanes, lengths)
    drivable, crosswalks = _areas(arms, half, width, lanes, square=cfg.arm_angle_jitter == 0)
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


def _jitter_arms(rng: np.random.Generator, jitter: float, arms: dict[int, Arm], width: float, margin: float) -> None:
    """Turn each arm by a uniform draw within +-``jitter`` degrees, then move the mouths of every two roads closer
    than ``margin`` out (0.25 m at a time) until all roads are ``margin`` apart, as the square box keeps them."""
    j = math.radians(jitter)
    for k in sorted(arms):
        ang = k * math.pi / 2 + float(rng.uniform(-j, j))
        arms[k].u = np.array([math.cos(ang), math.sin(ang)])
        arms[k].n = np.array([-arms[k].u[1], arms[k].u[0]])
    pairs = list(combinations(sorted(arms), 2))
    for _ in range(1000):  # arms stay > 45 degrees apart: a few metres of steps clear any pair
        roads = {k: _road(arm, width) for k, arm in arms.items()}
        close = [(a, b) for a, b in pairs if roads[a].distance(roads[b]) < margin]
        if not close:
            return
        for k in {k for pair in close for k in pair}:
            arms[k].start += 0.25
    raise RuntimeError("synthetic layout: the jittered arms' roads do not clear each other")  # not reached


def _bend_arms(rng: np.random.Generator, cfg: SyntheticWorldConfig, arms: dict[int, Arm], width: float) -> None:
    """Bend each arm with probability ``curved_arm_probability``: from ``arm_bend_offset`` beyond its mouth, at a
    curvature drawn from ``arm_curvature`` to either side, for at most `MAX_ARM_BEND`. A bend whose road comes within
    two sidewalks (`_SIDEWALK` each) of another road is halved, up to 4 times, then straightened."""
    for k in sorted(arms):  # every draw made for every arm, so one arm's outcome never shifts the next one's
        curved = bool(rng.random() < cfg.curved_arm_probability)
        kappa = float(rng.uniform(*cfg.arm_curvature)) * (1.0 if rng.random() < 0.5 else -1.0)
        offset = float(rng.uniform(*cfg.arm_bend_offset))
        if curved and kappa != 0.0 and offset < arms[k].length:
            arms[k].bend = arms[k].start + offset
            _set_curvature(arms[k], kappa)
    for k in sorted(arms):
        arm, halvings = arms[k], 0
        while arm.kappa != 0.0 and _bend_too_close(arm, arms, width):
            halvings += 1
            _set_curvature(arm, arm.kappa / 2 if halvings <= 4 else 0.0)


def _set_curvature(arm: Arm, kappa: float) -> None:
    arm.kappa = kappa
    arm.bend_length = 0.0 if kappa == 0.0 else min(arm.end - arm.bend, math.radians(MAX_ARM_BEND) / abs(kappa))
    if kappa == 0.0:
        arm.bend = math.inf


def _road(arm: Arm, width: float, s0: float | None = None, widen: float = 0.0) -> Polygon:
    """The arm's road from ``s0`` (default: its mouth) to its end, ``widen`` metres wider each side."""
    return Polygon(arm.outline(arm.start if s0 is None else s0, arm.end, -arm.n_out * width - widen,
                               arm.n_in * width + widen))


def _bend_too_close(arm: Arm, arms: dict[int, Arm], width: float) -> bool:
    """Whether ``arm``'s road from its bend on and another arm's road come within two sidewalks of each other."""
    bent = _road(arm, width, arm.bend, _SIDEWALK)
    return any(bent.intersects(_road(other, width, widen=_SIDEWALK)) for other in arms.values() if other is not arm)


def _add_straight_lanes(
    arms: dict[int, Arm], width: float, lanes: dict[int, LaneSegment], lengths: dict[int, float]
) -> None:
    """The arms' lane segments (straight, or following a bend) with their neighbours and successor chains (into
    ``lanes``)."""
    for arm in arms.values():
        s = arm.start + arm.breaks
        in_ids = [[_arm_lane(lanes, lengths, arm, s[c + 1], s[c], (i + 0.5) * width, width)
                   for c in range(len(s) - 1)] for i in range(arm.n_in)]
        out_ids = [[_arm_lane(lanes, lengths, arm, s[c], s[c + 1], -(j + 0.5) * width, width)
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
    arms: dict[int, Arm], width: float, lanes: dict[int, LaneSegment], lengths: dict[int, float],
) -> dict[str, Any]:
    """The connector lanes across the box for each approach lane's allowed manoeuvres (into ``lanes``); returns
    the `Layout` fields that describe them."""
    connectors: dict[tuple[int, int, str], int] = {}
    connector_exit: dict[int, tuple[int, int]] = {}
    lane_maneuvers: dict[int, frozenset[str]] = {}
    connector_turns: dict[int, str] = {}
    stop_sign_lanes: set[int] = set()
    for arm in arms.values():
        offered = tuple(m for m in MANEUVERS if (arm.k + _EXIT_ARM[m]) % 4 in arms)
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
                p0 = arm.point(arm.start, (i + 0.5) * width)
                p1 = exit_arm.point(exit_arm.start, -(j + 0.5) * width)
                cid = _new_lane(lanes, lengths, _bezier(p0, -arm.u, p1, exit_arm.u, m == STRAIGHT), width, True)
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


def _areas(arms: dict[int, Arm], half: float, width: float, lanes: dict[int, LaneSegment],
           square: bool) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """The drivable areas (the box and each arm's road) and the crosswalks, as polygons. The box is the square of
    half-size ``half`` (``square``: arms at multiples of 90 degrees), else the polygon through the arms' mouths
    (with any connector that bulges out of it)."""
    if square:
        box = np.array([[-half, -half], [half, -half], [half, half], [-half, half]])
    else:
        box = _mouth_polygon(arms, width, lanes)
    drivable = [box]
    crosswalks = []
    for arm in arms.values():
        lat_lo, lat_hi = -arm.n_out * width, arm.n_in * width
        drivable.append(arm.outline(arm.start - 0.5, arm.end, lat_lo, lat_hi))
        if arm.crosswalk is not None:  # (before any bend: ``arm_bend_offset`` starts beyond the widest crosswalk)
            c0, c1 = arm.start + arm.crosswalk[0], arm.start + arm.crosswalk[1]
            crosswalks.append(arm.point(np.array([c0, c1, c1, c0]), np.array([lat_lo, lat_lo, lat_hi, lat_hi])))
    return drivable, crosswalks


def _mouth_polygon(arms: dict[int, Arm], width: float, lanes: dict[int, LaneSegment]) -> np.ndarray:
    """``[N, 2]`` the box of angled arms: each arm's mouth (its kerb-to-kerb segment), joined to the next arm's
    counter-clockwise by a straight kerb, filled out by the connector lanes that leave it (turns into an acute
    corner bulge past that kerb)."""
    ring = np.array([arms[k].point(arms[k].start, lat) for k in sorted(arms)
                     for lat in (-arms[k].n_out * width, arms[k].n_in * width)])
    box = Polygon(ring)
    # (a sharp turn may fold its inner boundary; repaired, a fold's loop can come apart from the lane: left out below)
    connectors = [shapely.make_valid(Polygon(lane.polygon())) for lane in lanes.values() if lane.is_intersection]
    outside = [c for c in connectors if not box.covers(c)]
    if not outside:
        return ring
    merged = shapely.union_all([box, *outside])
    if merged.geom_type != "Polygon":
        merged = max((g for g in shapely.get_parts(merged) if g.geom_type == "Polygon"), key=lambda g: g.area)
    return np.asarray(merged.exterior.coords)[:-1]  # (holes, between a bulging turn and the kerb, filled)
