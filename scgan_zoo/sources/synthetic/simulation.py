"""How the traffic moves: a vectorised IDM car follower along each agent's route, 10 Hz.

Longitudinal motion is an IDM car follower whose leader is the nearest vehicle ahead along the own
route (including the first 8 m of connectors diverging from the own approach lane, and connectors
merging into the own exit lane, by distance to the merge point), and whose desired speed is the
agent's speed cap (`scgan_zoo.sources.synthetic.traffic`), read a little ahead. Vehicles at a stop
sign stop at the line (at rest within their minimum gap and ``STOP_REACH`` of it) for their dwell
time, then go; at a red light (an option) they stop there the same way and go when it turns green. Vehicles enter at the far end of their approach (waiting
until there is room) or start mid-route at t=0, and leave (become invalid) when they run off the end of
their exit road: every actor is valid on one contiguous run. Not modelled: yielding to crossing
traffic inside the box (paths of crossing vehicles may briefly overlap there), lane changes, signal
cycles (a red light turns green once). `simulated_states` turns the simulated arc lengths into true ``[x, y, v, a, heading,
heading_rate]`` states (speed, IDM acceleration, path heading, speed x path curvature).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scgan_zoo.geometry import HEADING, X, Y
from scgan_zoo.scene import DT
from scgan_zoo.sources.synthetic.layout import Layout
from scgan_zoo.sources.synthetic.traffic import GRID, Agent

_PREVIEW = 1.0  # seconds of look-ahead on the speed cap
_DIVERGE_WINDOW = 8.0  # metres into a diverging connector where a car still counts as a leader
STOP_REACH = 1.0  # metres beyond its minimum gap from the stop position where a stopped car waits out its dwell


@dataclass
class Sim:
    s: np.ndarray  # [N, T] route arc length
    v: np.ndarray  # [N, T]
    a: np.ndarray  # [N, T]
    valid: np.ndarray  # [N, T]
    stopping: np.ndarray | None = None  # [N, T] bool: still to stop at a stop sign (the state before step t)
    stop_timer: np.ndarray | None = None  # [N, T] s spent stopped at it so far


def simulate(agents: list[Agent], layout: Layout, T: int) -> Sim:
    """Vectorised IDM along each agent's route; see the module docstring."""
    N = len(agents)
    sim = Sim(np.zeros((N, T)), np.zeros((N, T)), np.zeros((N, T)), np.zeros((N, T), dtype=bool),
              np.zeros((N, T), dtype=bool), np.zeros((N, T)))
    if N == 0:
        return sim
    traffic = _Traffic(agents, layout)
    for t in range(T):
        if traffic.waiting.any():
            traffic.enter(t)
        sim.valid[:, t] = traffic.active
        sim.s[:, t] = traffic.s
        sim.v[:, t] = traffic.v
        sim.stopping[:, t], sim.stop_timer[:, t] = traffic.stopping, traffic.stop_timer
        sim.a[:, t] = traffic.step(t * DT)
    return sim


class _Traffic:
    """The state of the simulation (one row per agent) and its two steps: `enter` (agents whose entry
    time has come join where they fit) and `step` (one IDM update of the active agents)."""

    def __init__(self, agents: list[Agent], layout: Layout) -> None:
        N = len(agents)
        col = {lid: c for c, lid in enumerate(layout.lanes)}
        self.offset, self.diverging = _route_offsets(agents, layout, col)
        sizes = np.array([len(ag.route.lane_at) for ag in agents])
        self.start = np.concatenate([[0], np.cumsum(sizes)[:-1]])
        self.last = sizes - 1
        lut = np.zeros(max(col) + 1, dtype=np.int64)
        lut[list(col)] = list(col.values())
        self.lane_flat = lut[np.concatenate([ag.route.lane_at for ag in agents])]
        self.cap_flat = np.concatenate([ag.speed_cap for ag in agents])
        attr = {name: np.array([getattr(ag, name) for ag in agents], dtype=np.float64)
                for name in ("length", "a_max", "b_comf", "headway", "min_gap", "s_entry", "t_entry", "v_entry",
                             "stop_s", "stop_dwell", "release_time")}
        self.v_entry, self.stop_dwell, self.release_time = attr["v_entry"], attr["stop_dwell"], attr["release_time"]
        self.route_len = np.array([ag.route.length for ag in agents])
        self.interacts = np.array([ag.interacts for ag in agents])
        half_len = 0.5 * attr["length"]
        self.half_sum = half_len[:, None] + half_len[None, :]
        self.not_self = ~np.eye(N, dtype=bool)
        self.a_max, self.headway, self.min_gap = attr["a_max"], attr["headway"], attr["min_gap"]
        self.two_sqrt_ab = 2.0 * np.sqrt(self.a_max * attr["b_comf"])
        self.stop_s, self.t_entry = attr["stop_s"], attr["t_entry"]
        self.s, self.v = attr["s_entry"].copy(), np.zeros(N)
        self.active, self.waiting = np.zeros(N, dtype=bool), np.ones(N, dtype=bool)
        self.stopping = np.isfinite(self.stop_s) & (self.stop_s > self.s)
        self.stop_timer = np.zeros(N)
        self.ar = np.arange(N)

    def lane_positions(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Each agent's index into the flat route tables, its lane column and its position on that lane."""
        idx = self.start + np.minimum((self.s * (1.0 / GRID)).astype(np.int64), self.last)  # s >= 0 always
        lane = self.lane_flat[idx]
        return idx, lane, self.s - self.offset[self.ar, lane]

    def admissible(self, i: int, v_i: float) -> tuple[bool, float, float]:
        """Whether agent i fits at its position among active agents, the gap it needs, a safe speed."""
        s, offset, diverging, half_sum = self.s, self.offset, self.diverging, self.half_sum
        _, lane, local = self.lane_positions()
        others = self.active & self.interacts & self.not_self[i] & ~(diverging[i, lane] & (local > _DIVERGE_WINDOW))
        pos = offset[i, lane] + local  # others' positions along i's route (nan: not on it)
        ahead = others & (pos >= s[i])
        gap_a = np.min(pos[ahead] - s[i] - half_sum[i, ahead], initial=np.inf)
        pos_i = offset[:, lane[i]] + local[i]  # i's position along the others' routes
        behind = self.active & self.interacts & self.not_self[i] & (pos_i >= s)
        behind &= ~(diverging[:, lane[i]] & (local[i] > _DIVERGE_WINDOW))
        gap_b = np.min(pos_i[behind] - s[behind] - half_sum[i, behind], initial=np.inf)
        need = self.min_gap[i] + 0.5 * self.headway[i] * v_i
        if gap_a < need or gap_b < need:
            return False, need, v_i
        if np.isfinite(gap_a):
            v_lead = float(self.v[ahead][np.argmin(pos[ahead])])
            v_i = min(v_i, v_lead + (gap_a - self.min_gap[i]) / self.headway[i])
        return True, need, max(v_i, 0.0)

    def enter(self, t: int) -> None:
        """Agents whose entry time has come join, farthest along first, where they fit; at t = 0 an initial
        placement that collides is moved back along the route (or, pushed off the map, enters later)."""
        s = self.s
        pending = np.flatnonzero(self.waiting & (self.t_entry <= t * DT + 1e-9))
        for i in pending[np.argsort(-s[pending], kind="stable")]:
            ok = not self.interacts[i]
            v_i = min(self.v_entry[i], float(self.cap_flat[self.lane_positions()[0][i]]))
            while not ok:
                v_i = min(self.v_entry[i], float(self.cap_flat[self.lane_positions()[0][i]]))
                ok, need, v_safe = self.admissible(i, v_i)
                if ok:
                    v_i = v_safe
                elif t > 0 or s[i] <= 0.0:
                    break  # wait at the entry point; retried next step
                else:
                    s[i] -= need + 2.0  # initial placement collides: move back along the route
                    if s[i] <= 0.0:  # pushed off the map: enter later instead
                        self.t_entry[i] = -s[i] / max(v_i, 1.0)
                        s[i] = 0.0
                        break
            if ok:
                self.active[i], self.waiting[i], self.v[i] = True, False, v_i
        if t == 0:
            self.stopping &= self.stop_s > s

    def step(self, now: float) -> np.ndarray:
        """One IDM update of the active agents (leaders on the route, stop lines) at scene time ``now`` (s);
        returns the accelerations."""
        s, v = self.s, self.v
        idx, lane, local = self.lane_positions()
        ahead = self.offset[:, lane] + (local - s[:, None])  # [i, j]: how far j is ahead along i's route
        mask = (self.active & self.interacts) & (ahead > 0) & self.not_self
        mask &= ~(self.diverging[:, lane] & (local > _DIVERGE_WINDOW))
        gap = np.where(mask, ahead - self.half_sum, np.inf)
        lead = np.argmin(gap, axis=1)
        gap_min = gap[self.ar, lead]
        v_lead = v[lead]
        gap_stop = np.where(self.stopping, self.stop_s - s, np.inf)
        use_stop = gap_stop < gap_min
        gap_min = np.where(use_stop, gap_stop, np.where(self.interacts, gap_min, np.inf))
        v_lead = np.where(use_stop, 0.0, v_lead)

        # The IDM lags a falling desired speed; also reading the cap a little ahead keeps curve
        # speeds close to the lateral-acceleration limit.
        preview = self.start + np.minimum(((s + _PREVIEW * v) * (1.0 / GRID)).astype(np.int64), self.last)
        v0 = np.maximum(np.minimum(self.cap_flat[idx], self.cap_flat[preview]), 0.5)
        s_star = self.min_gap + np.maximum(0.0, v * self.headway + v * (v - v_lead) / self.two_sqrt_ab)
        interaction = np.where(gap_min < np.inf, (s_star / np.maximum(gap_min, 0.1)) ** 2, 0.0)
        acc = np.minimum(np.maximum(self.a_max * (1.0 - (v / v0) ** 4 - interaction), -8.0), self.a_max)
        v_new = np.where(self.active, np.maximum(v + acc * DT, 0.0), v)
        accel = (v_new - v) * (1.0 / DT)

        # Stop-sign bookkeeping: count the time spent (nearly) stopped at the line, then release. The IDM
        # brings a car to rest about its minimum gap short of the stop position (1.5-3 m), so "at the line"
        # is within that gap and a metre (world version 2; a fixed 2 m held most cars there for good).
        self.stop_timer += DT * (self.stopping & self.active & (v < 0.3) & (gap_stop < self.min_gap + STOP_REACH))
        # A red light (release_time) holds it until green whatever it has waited.
        self.stopping &= (self.stop_timer < self.stop_dwell) | (now < self.release_time)

        self.s = s + 0.5 * (v + v_new) * DT
        self.v = v_new
        self.active &= self.s < self.route_len
        return accel


def _route_offsets(agents: list[Agent], layout: Layout, col: dict[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Per agent and lane column: the route arc length where the lane starts (NaN: not on the route), and
    whether it is a diverging connector.

    Connectors that leave the same approach lane (diverge) or enter the same exit lane (merge) as an
    agent's own connector also hold leaders: a car just ahead on a diverging connector is still in the
    way for a few metres, and merging cars queue by their distance to the merge point.
    """
    N = len(agents)
    offset = np.full((N, len(col)), np.nan)
    diverging = np.zeros((N, len(col)), dtype=bool)
    lanes = layout.lanes
    for i, ag in enumerate(agents):
        for lid, s0 in ag.route.lane_start.items():
            offset[i, col[lid]] = s0
        cid = next(lid for lid in ag.route.lane_ids if lanes[lid].is_intersection)
        approach, exit_lane = lanes[cid].predecessors[0], lanes[cid].successors[0]
        for other in lanes[approach].successors:
            if other != cid:
                offset[i, col[other]] = ag.route.lane_start[cid]
                diverging[i, col[other]] = True
        for other in lanes[exit_lane].predecessors:
            if other != cid:
                offset[i, col[other]] = ag.route.lane_start[exit_lane] - layout.lane_lengths[other]
    return offset, diverging


def simulated_states(agents: list[Agent], sim: Sim, layout: Layout) -> tuple[np.ndarray, list[list[int]]]:
    """True ``[N, T, 6]`` states (local frame) of the simulated agents and their observed lane paths."""
    N, T = sim.s.shape
    states = np.zeros((N, T, 6))
    paths: list[list[int]] = []
    for i, ag in enumerate(agents):
        r = ag.route
        f = np.clip(sim.s[i] / GRID, 0.0, len(r.heading) - 1.0)
        i0 = np.minimum(f.astype(np.int64), len(r.heading) - 2)
        w = (f - i0)[:, None]
        xy = r.xy[i0] * (1 - w) + r.xy[i0 + 1] * w
        h = r.heading[i0] * (1 - w[:, 0]) + r.heading[i0 + 1] * w[:, 0]
        kappa = r.curvature[np.rint(f).astype(np.int64)]
        xy = xy + ag.lateral_offset * np.stack([-np.sin(h), np.cos(h)], axis=1)
        states[i, :, X], states[i, :, Y] = xy[:, 0], xy[:, 1]
        states[i, :, 2], states[i, :, 3] = sim.v[i], sim.a[i]
        states[i, :, HEADING], states[i, :, 5] = h, sim.v[i] * kappa
        seen = np.flatnonzero(sim.valid[i])
        if seen.size:
            first = r.lane_ids.index(int(r.lane_at[min(int(f[seen[0]]), len(r.lane_at) - 1)]))
            last = r.lane_ids.index(int(r.lane_at[min(int(f[seen[-1]]), len(r.lane_at) - 1)]))
            paths.append(r.lane_ids[first : last + 1])
        else:
            paths.append([])
    return states, paths
