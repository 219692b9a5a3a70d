"""How the traffic moves: a vectorised IDM car follower along each agent's route, 10 Hz.

Longitudinal motion is an IDM car follower whose leader is the nearest vehicle ahead along the own
route (including the first 8 m of connectors diverging from the own approach lane, and connectors
merging into the own exit lane, by distance to the merge point), and whose desired speed is the
agent's speed cap (`scgan_zoo.sources.synthetic.traffic`), read a little ahead. Vehicles at a stop
sign stop at the line (at rest within their minimum gap and ``STOP_REACH`` of it) for their dwell
time, then go; at a red light (an option) they stop there the same way and go when it turns green. Vehicles enter at the far end of their approach (waiting
until there is room) or start mid-route at t=0, and leave (become invalid) when they run off the end of
their exit road: every actor is valid on one contiguous run.

Two options, on by default since world version 3 (with them off nothing of theirs runs):

* **Lane changes** (``lane_change_probability``): during its lateral move a vehicle is in both lanes, a leader
  for the traffic of each (by the other lane's position beside it) and following the leaders of each: the lane
  it leaves until its move ends, the lane it joins from its move's start. Before the move it checks the gap in
  the lane it joins at the time it gets there and waits at the move's start until it has one
  (`_Traffic._lane_change_hold`).
* **Yielding** (``yield_to_oncoming``): left turners wait before the conflict area with oncoming straight and
  right-turning traffic (where their paths come within `CONFLICT_CLEARANCE`, `conflict_zones`) until no such
  vehicle would reach it within their critical gap; a waiting turner is a leader for those behind it, so queues
  form; an oncoming vehicle does not drive into a committed turner's area (`_Traffic._yield_hold`).

Not modelled: yielding to other crossing traffic inside the box (paths of crossing vehicles may briefly overlap
there), signal cycles (a red light turns green once). `simulated_states` turns the simulated arc lengths into
true ``[x, y, v, a, heading, heading_rate]`` states (speed, IDM acceleration, path heading, speed x path curvature).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scgan_zoo.geometry import HEADING, X, Y
from scgan_zoo.scene import DT
from scgan_zoo.sources.synthetic.config import LEFT
from scgan_zoo.sources.synthetic.layout import Layout
from scgan_zoo.sources.synthetic.traffic import GRID, Agent

_PREVIEW = 1.0  # seconds of look-ahead on the speed cap
_DIVERGE_WINDOW = 8.0  # metres into a diverging connector where a car still counts as a leader
STOP_REACH = 1.0  # metres beyond its minimum gap from the stop position where a stopped car waits out its dwell
CONFLICT_CLEARANCE = 2.5  # metres between two paths' centrelines within which their vehicles could touch
_CHANGE_LOOKAHEAD = 10.0  # metres (beyond the braking distance) before its move where a lane changer checks its gap


@dataclass
class Sim:
    s: np.ndarray  # [N, T] route arc length
    v: np.ndarray  # [N, T]
    a: np.ndarray  # [N, T]
    valid: np.ndarray  # [N, T]
    stopping: np.ndarray | None = None  # [N, T] bool: still to stop at a stop sign (the state before step t)
    stop_timer: np.ndarray | None = None  # [N, T] s spent stopped at it so far
    committed: np.ndarray | None = None  # [N, T] bool: a left turner that no longer yields (the state before step t)


def simulate(agents: list[Agent], layout: Layout, T: int) -> Sim:
    """Vectorised IDM along each agent's route; see the module docstring."""
    N = len(agents)
    sim = Sim(np.zeros((N, T)), np.zeros((N, T)), np.zeros((N, T)), np.zeros((N, T), dtype=bool),
              np.zeros((N, T), dtype=bool), np.zeros((N, T)), np.zeros((N, T), dtype=bool))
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
        sim.committed[:, t] = traffic.committed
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
        self.length = attr["length"]
        self.b_comf = attr["b_comf"]
        self.committed = np.zeros(N, dtype=bool)
        self.accel = np.zeros(N)  # of the last step
        self.changes = any(ag.route.change is not None for ag in agents)
        if self.changes:
            self._init_lane_changes(agents, layout, col, lut)
        self.yields = any(np.isfinite(ag.critical_gap) for ag in agents)
        if self.yields:
            self._init_yielding(agents, layout, col)

    def _init_lane_changes(self, agents: list[Agent], layout: Layout, col: dict[int, int], lut: np.ndarray) -> None:
        """Lane-change tables: per agent its move's route arc lengths (inf: none), per agent and lane column
        whether the column is of the lane it leaves (``leaving``: seen until its move ends) or joins
        (``joining``: seen from its move's start), and per route sample the column of the other lane (-1: none)."""
        N, C = len(agents), len(col)
        self.change_start, self.change_end = np.full(N, np.inf), np.full(N, np.inf)
        self.leaving, self.joining = np.zeros((N, C), dtype=bool), np.zeros((N, C), dtype=bool)
        self.to_lane, self.from_lane = np.full(N, -1), np.full(N, -2)  # columns of the lanes' last segments
        for i, ag in enumerate(agents):
            ch = ag.route.change
            if ch is None:
                continue
            self.change_start[i], self.change_end[i] = ch.start, ch.start + ch.length
            arm = next(a for a in layout.arms.values()
                       if ch.from_lane < a.n_in and ag.route.lane_ids[0] in a.in_chain[ch.from_lane])
            self.to_lane[i] = col[arm.in_chain[ch.to_lane][-1]]
            self.from_lane[i] = col[arm.in_chain[ch.from_lane][-1]]
            for lid, s0 in ag.route.side_lanes.items():
                self.offset[i, col[lid]] = s0
            self.leaving[i, [col[lid] for lid in arm.in_chain[ch.from_lane]]] = True
            self.joining[i, [col[lid] for lid in arm.in_chain[ch.to_lane]]] = True
        beside = np.concatenate([ag.route.lane_beside if ag.route.lane_beside is not None
                                 else np.zeros(len(ag.route.lane_at), dtype=np.int64) for ag in agents])
        self.beside_flat = np.where(beside > 0, lut[beside], -1)

    def _init_yielding(self, agents: list[Agent], layout: Layout, col: dict[int, int]) -> None:
        """Yielding tables (`conflict_zones`): per pair (turner i, oncoming j) the route arc lengths of their
        conflict area along i's route (``zone_in``, ``zone_out``) and along j's (``other_in``, ``other_out``), NaN
        where they do not conflict; per turner the position it waits at (its front at its first zone)."""
        N = len(agents)
        zones = layout.__dict__.get("_conflict_zones")
        if zones is None:  # the oracle builds many `_Traffic`s of one layout: computed once per layout
            zones = layout.__dict__["_conflict_zones"] = conflict_zones(layout)
        conn = [_connector_of(layout, ag) for ag in agents]
        start = np.array([ag.route.lane_start[c] for ag, c in zip(agents, conn, strict=True)])
        self.critical_gap = np.array([ag.critical_gap for ag in agents])
        self.zone_in, self.zone_out = np.full((N, N), np.nan), np.full((N, N), np.nan)
        self.other_in, self.other_out = np.full((N, N), np.nan), np.full((N, N), np.nan)
        for i in np.flatnonzero(np.isfinite(self.critical_gap) & self.interacts):
            for j in np.flatnonzero(self.interacts):
                z = zones.get((conn[i], conn[j]))
                if z is not None and j != i:
                    self.zone_in[i, j], self.zone_out[i, j] = start[i] + z[0], start[i] + z[1]
                    self.other_in[i, j], self.other_out[i, j] = start[j] + z[2], start[j] + z[3]
        self.conflict = np.isfinite(self.zone_in)
        self.can_yield = self.conflict.any(axis=1)
        self.yield_rows, self.yield_cols = np.flatnonzero(self.can_yield), np.flatnonzero(self.conflict.any(axis=0))
        first = np.min(np.where(self.conflict, self.zone_in, np.inf), axis=1)
        self.yield_pos = first - 0.5 * self.length  # centre position with the front at the first conflict area

    def lane_positions(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Each agent's index into the flat route tables, its lane column and its position on that lane."""
        idx = self.start + np.minimum((self.s * (1.0 / GRID)).astype(np.int64), self.last)  # s >= 0 always
        lane = self.lane_flat[idx]
        return idx, lane, self.s - self.offset[self.ar, lane]

    def gaps(self, level: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Each agent's index into the flat route tables and ``[i, j]`` the bumper gap from i to j where j is an
        active leader of i (ahead along i's route, on a lane i sees; inf: not a leader). During a lane change
        a vehicle is in both lanes (a leader on each), and sees each one's traffic (the lane it leaves until its
        move ends, the one it joins from its start). ``level``: one level with i counts as ahead too (entering)."""
        s = self.s
        idx, lane, local = self.lane_positions()
        ahead = self.offset[:, lane] + (local - s[:, None])  # [i, j]: how far j is ahead along i's route
        mask = (self.active & self.interacts) & ((ahead >= 0) if level else (ahead > 0)) & self.not_self
        mask &= ~(self.diverging[:, lane] & (local > _DIVERGE_WINDOW))
        gap = np.where(mask, ahead - self.half_sum, np.inf)
        if self.changes:
            hidden = self.leaving & (s >= self.change_end)[:, None] | self.joining & (s < self.change_start)[:, None]
            gap[hidden[:, lane]] = np.inf
            lane2 = self.beside_flat[idx]
            has2 = lane2 >= 0
            l2 = np.where(has2, lane2, 0)
            ahead2 = self.offset[:, l2] + ((s - self.offset[self.ar, l2]) - s[:, None])
            mask2 = (self.active & self.interacts & has2) & ((ahead2 >= 0) if level else (ahead2 > 0)) & self.not_self
            mask2 &= ~hidden[:, l2]
            gap = np.minimum(gap, np.where(mask2, ahead2 - self.half_sum, np.inf))
        return idx, gap

    def admissible(self, i: int, v_i: float) -> tuple[bool, float, float]:
        """Whether agent i fits at its position among active agents, the gap it needs, a safe speed."""
        if self.changes:
            return self._admissible_by_gaps(i, v_i)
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

    def _admissible_by_gaps(self, i: int, v_i: float) -> tuple[bool, float, float]:
        """`admissible` by the gap matrix (`gaps`: both lanes of a vehicle changing lanes)."""
        was = self.active[i]
        self.active[i] = True
        _, gap = self.gaps(level=True)
        self.active[i] = was
        behind = self.active & self.interacts & self.not_self[i]
        gap_a, gap_b = float(gap[i].min()), float(np.min(gap[behind, i], initial=np.inf))
        need = self.min_gap[i] + 0.5 * self.headway[i] * v_i
        if gap_a < need or gap_b < need or not self._may_enter_changing(i, v_i):
            return False, need, v_i
        if np.isfinite(gap_a):
            v_i = min(v_i, float(self.v[np.argmin(gap[i])]) + (gap_a - self.min_gap[i]) / self.headway[i])
        return True, need, max(v_i, 0.0)

    def _may_enter_changing(self, i: int, v_i: float) -> bool:
        """Whether agent i, entering at speed ``v_i`` too close to its lane change's start to stop before it, has
        room in the lane it joins (`_change_clear`); True when it can stop (it checks later) or has begun."""
        start = self.change_start[i]
        if not self.s[i] < start < self.s[i] + v_i * v_i / (2.0 * self.b_comf[i]) + self.min_gap[i]:
            return True
        was = self.v[i]
        self.v[i] = v_i
        clear = bool(self._change_clear(np.array([i]))[0])
        self.v[i] = was
        return clear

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
        idx, gap = self.gaps()
        lead = np.argmin(gap, axis=1)
        gap_min = gap[self.ar, lead]
        v_lead = v[lead]
        gap_stop = np.where(self.stopping, self.stop_s - s, np.inf)
        # The IDM lags a falling desired speed; also reading the cap a little ahead keeps curve
        # speeds close to the lateral-acceleration limit.
        preview = self.start + np.minimum(((s + _PREVIEW * v) * (1.0 / GRID)).astype(np.int64), self.last)
        v0 = np.maximum(np.minimum(self.cap_flat[idx], self.cap_flat[preview]), 0.5)
        hold = gap_stop  # standing obstacles: the stop line, and (options) a lane change's or a yield's wait
        if self.changes:
            hold = np.minimum(hold, self._lane_change_hold())
        if self.yields and self.yield_rows.size:
            hold = np.minimum(hold, self._yield_hold(v0))
        use_stop = hold < gap_min
        gap_min = np.where(use_stop, hold, np.where(self.interacts, gap_min, np.inf))
        v_lead = np.where(use_stop, 0.0, v_lead)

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
        self.accel = accel
        return accel

    def _lane_change_hold(self) -> np.ndarray:
        """``[N]`` the gap to where a vehicle's lane change starts, for those that must wait there (inf: none):
        within its braking distance (and `_CHANGE_LOOKAHEAD`) of its move's start, one without room in the lane
        it joins (`_change_clear`) waits before the start until it has room."""
        s, v = self.s, self.v
        pending = self.active & (s < self.change_start)
        near = pending & (self.change_start - s < v * v / (2.0 * self.b_comf) + self.min_gap + _CHANGE_LOOKAHEAD)
        hold = np.full(len(s), np.inf)
        if near.any():
            rows = np.flatnonzero(near)
            wait = rows[~self._change_clear(rows)]
            hold[wait] = (self.change_start - s)[wait]
        return hold

    def _change_clear(self, rows: np.ndarray) -> np.ndarray:
        """``[R]`` whether the lane each of ``rows`` (vehicles before their lane change) joins has room for it:
        now and when it gets to its move's start (every vehicle there, and every other vehicle about to change
        into it, moved on at its speed), the gap ahead of it is at least its minimum gap plus half its headway
        (times its speed), and the one behind it that of the follower."""
        s, v = self.s, self.v
        pending = self.active & (s < self.change_start)
        idx, lane, local = self.lane_positions()
        lane2 = self.beside_flat[idx]
        l2 = np.where(lane2 >= 0, lane2, 0)
        dt = (self.change_start[rows] - s[rows]) / np.maximum(v[rows], 1.0)
        joining = self.joining[rows]
        pos = np.where(joining[:, lane], self.offset[rows][:, lane] + local, np.nan)
        local2 = s - self.offset[self.ar, l2]
        pos2 = np.where(joining[:, l2] & (lane2 >= 0), self.offset[rows][:, l2] + local2, np.nan)
        # others about to change into the same lane (same arm: the same arc lengths along the approach)
        same = (self.to_lane[rows][:, None] == self.to_lane[None, :]) & pending[None, :]
        pos3 = np.where(same, s[None, :], np.nan)
        # Priority among those about to change: a vehicle waits for the ones ahead of it that change into its
        # target lane or out of it into its own, never for those behind (who wait for it): no two wait for each
        # other.
        swaps = self.to_lane[None, :] == self.to_lane[rows][:, None]
        swaps |= self.to_lane[None, :] == self.from_lane[rows][:, None]
        waits_for_me = pending[None, :] & swaps & (s[None, :] < s[rows][:, None])
        others = (self.active & self.interacts)[None, :] & self.not_self[rows] & ~waits_for_me
        need = self.min_gap + 0.5 * self.headway * v
        clear = np.ones(rows.shape[0], dtype=bool)
        for p in (pos, pos2, pos3):
            for when, at in ((0.0, s[rows]), (dt, self.change_start[rows])):  # now, and when it gets there
                q = p + v[None, :] * np.asarray(when)[..., None]
                ahead_ok = q - at[:, None] - self.half_sum[rows] >= need[rows][:, None]
                behind_ok = at[:, None] - q - self.half_sum[rows] >= need[None, :]
                clear &= ~(np.isfinite(q) & others & ~ahead_ok & ~behind_ok).any(axis=1)
        return clear

    def _yield_hold(self, v0: np.ndarray) -> np.ndarray:
        """``[N]`` the gap to a standing obstacle a yielding rule puts in front of a vehicle (inf: none).

        A left turner that has not committed waits with its front at its first conflict area while an oncoming
        vehicle (straight or turning right, not held at its own stop line, not yet past their conflict area) would
        reach that area within its critical gap of the turner's own arrival there (arrival times at the current
        speed, the oncoming vehicle's at its current acceleration, if it speeds up, the turner's at its maximum,
        up to their desired speeds: a queue crawling at its leaders' pace is not taken to rush ahead). It commits
        (yields no more) when it is within its minimum gap and `STOP_REACH` of its waiting position and nobody is
        to be yielded to, or once it is past that position. An oncoming vehicle, in turn, stops short of the conflict area of a
        committed turner still in or before it when it would otherwise get there before the turner is out of
        it (plus a second): a body already in the area is not driven into.
        """
        s, v, half = self.s, self.v, 0.5 * self.length
        rows, cols = self.yield_rows, self.yield_cols  # turners with a conflict, vehicles they conflict with
        v_top = np.maximum(v0, v)
        conflict = self.conflict[np.ix_(rows, cols)]
        s_j, half_j = s[cols][None, :], half[cols][None, :]
        front_j = self.other_in[np.ix_(rows, cols)] - half_j - s_j  # [i, j]: how far j's front is from the area
        not_past_j = s_j - half_j < self.other_out[np.ix_(rows, cols)]
        a_j = np.clip(self.accel, 0.0, self.a_max)[cols][None, :]
        t_j = _arrival_time(np.maximum(front_j, 0.0), v[cols][None, :], a_j, v_top[cols][None, :])
        s_i, v_i, half_i, a_i = s[rows], v[rows], half[rows], self.a_max[rows]
        d_i = self.yield_pos[rows] - s_i
        t_i = _arrival_time(np.maximum(d_i, 0.0), v_i, a_i, v_top[rows])
        moving = (self.active & ~self.stopping)[cols][None, :]
        must = conflict & moving & not_past_j & self.not_self[np.ix_(rows, cols)]
        must &= t_j < (t_i + self.critical_gap[rows])[:, None]
        active_i = self.active[rows]
        yielding = active_i & ~self.committed[rows] & (d_i > 0) & must.any(axis=1)
        self.committed[rows] |= active_i & ((d_i <= 0) | (~yielding & (d_i < self.min_gap[rows] + STOP_REACH)))
        hold = np.full(len(s), np.inf)
        hold[rows] = np.where(yielding, d_i, np.inf)
        # oncoming vehicles and committed turners in (or before) their area
        in_i = self.committed[rows] & active_i
        rest_i = self.zone_out[np.ix_(rows, cols)] - s_i[:, None] + half_i[:, None]  # [i, j]: i's rear to leaving it
        leave_i = _arrival_time(np.maximum(rest_i, 0.0), v_i[:, None], a_i[:, None], v_top[rows][:, None])
        blocks = conflict & in_i[:, None] & (rest_i > 0) & (front_j > 0) & (t_j < leave_i + 1.0)
        hold[cols] = np.minimum(hold[cols], np.min(np.where(blocks, front_j, np.inf), axis=0))
        return hold


def _arrival_time(d: np.ndarray, v: np.ndarray, a: np.ndarray, v_top: np.ndarray) -> np.ndarray:
    """Seconds to cover ``d`` metres from speed ``v`` accelerating at ``a`` (>= 0) up to ``v_top`` (>= v), then at it
    (at least 0.1 m/s)."""
    v_top = np.maximum(v_top, 0.1)
    speeds_up = a > 1e-6
    a = np.where(speeds_up, a, 1.0)
    t_acc = np.where(speeds_up, (v_top - v) / a, 0.0)
    d_acc = 0.5 * (v + v_top) * t_acc
    accelerating = (np.sqrt(v * v + 2.0 * a * d) - v) / a
    cruise = np.where(speeds_up, v_top, np.maximum(v, 0.1))
    return np.where(speeds_up & (d <= d_acc), accelerating, t_acc + (d - d_acc) / cruise)


def conflict_zones(layout: Layout) -> dict[tuple[int, int], tuple[float, float, float, float]]:
    """``(left connector, oncoming connector) -> (z_in, z_out, w_in, w_out)``: where a left turn's path and an
    oncoming straight or right turn's path come within `CONFLICT_CLEARANCE` of each other, as arc lengths along
    the left connector (``z``) and along the oncoming one (``w``); pairs that never do are left out (a right turn
    into another lane of the exit road)."""
    turn_of = {cid: key for key, cid in layout.connectors.items()}  # cid -> (arm, lane, manoeuvre)
    dense = {cid: _dense(layout.lanes[cid].centerline) for cid in turn_of}
    zones = {}
    for cl, (arm_l, _, m_l) in turn_of.items():
        if m_l != LEFT:
            continue
        p, sp = dense[cl]
        for co, (arm_o, _, m_o) in turn_of.items():
            if m_o == LEFT or arm_o != (arm_l + 2) % 4:
                continue
            q, sq = dense[co]
            near = np.hypot(p[:, None, 0] - q[None, :, 0], p[:, None, 1] - q[None, :, 1]) < CONFLICT_CLEARANCE
            if near.any():
                zl, zo = sp[near.any(axis=1)], sq[near.any(axis=0)]
                zones[(cl, co)] = (float(zl.min()), float(zl.max()), float(zo.min()), float(zo.max()))
    return zones


def _dense(line: np.ndarray, spacing: float = 0.25) -> tuple[np.ndarray, np.ndarray]:
    """A polyline's points every ``spacing`` metres of arc length, and their arc lengths."""
    step = np.diff(line, axis=0)
    cum = np.concatenate([[0.0], np.cumsum(np.sqrt(step[:, 0] ** 2 + step[:, 1] ** 2))])
    g = np.arange(0.0, cum[-1] + spacing, spacing)
    return np.stack([np.interp(g, cum, line[:, 0]), np.interp(g, cum, line[:, 1])], axis=1), np.minimum(g, cum[-1])


def _connector_of(layout: Layout, agent: Agent) -> int:
    """The id of the connector lane on an agent's route (every route crosses the box once)."""
    return next(lid for lid in agent.route.lane_ids if layout.lanes[lid].is_intersection)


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
