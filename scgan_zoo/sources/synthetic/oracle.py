"""The synthetic world's distribution oracle: the futures the world could have produced from a sample's past.

A sample of the synthetic world (`scgan_zoo.sources.synthetic`) is one vehicle at one step t_c with one
logged future. The world that made it could have made others from the same past: the vehicle's manoeuvre
and its driver's parameters were random draws, and its past pins only some of them down. `SyntheticOracle`
draws those futures by re-simulating the target with the world's own code (`draw_vehicle` for the draws,
`_Traffic` for the car follower and the stop signs, `simulated_states` for the positions), so every
`SyntheticWorldConfig` option that shapes a vehicle or the traffic shapes the oracle too.

What is kept, what is drawn again
---------------------------------
* **Kept** (the past shows it, or the world fixed it before the past): the vehicle's approach lane, type,
  size, lateral offset in its lane and whether its approach's stop sign or red light applies to it (where it
  stops is then the world's rule on the draw's own route); its state from the first history step on (position along its route, speed, time already waited at the stop line), the
  world's own, without tracker noise.
* **Drawn again** from the world's prior (`draw_vehicle`): the manoeuvre among those its lane allows while
  the vehicle is still before its connector at t_c (once in the connector its path shows it), and every
  driver parameter: desired speed, curve comfort (lateral acceleration), maximum acceleration, comfortable
  braking, headway, minimum gap, stop dwell and (``yield_to_oncoming``) critical gap; whether a left turner
  waiting at t_c already committed to go is kept.
* **Lane changes** (``lane_change_probability``): one begun by t_c is kept (its lane, where and how long; the
  manoeuvre is drawn among those of its target lane); otherwise whether, into which lane and where the vehicle
  changes is drawn again, and a draw whose change would have begun by t_c (its past shows none) gets weight 0
  (where no draw is left, which takes every draw changing by then, the weights stand).
* **Other actors** are replayed as they were: their simulated (noise-free) tracks, which the re-simulated
  target follows as leaders but which do not react to it (a follower may drive through a target that
  brakes harder than the logged one). The draws never see each other.

Conditioning on the past (importance sampling)
-----------------------------------------------
``candidates`` (M) draws are made from the prior and each is run through the sample's history window with
the logged states forced on it (teacher forcing): at every history row the car follower gives the
acceleration that draw would have had there. The history's logged accelerations (its ``a`` column: the
true acceleration plus the tracker's AR(1) noise, std ``accel_noise``, correlation ``noise_correlation``
per 0.1 s) give each draw its likelihood, Gaussian with that noise's covariance (std at least
`ACCEL_NOISE_FLOOR`: with noise-free tracks the exact posterior is a point no draw hits). A draw whose
driver would have braked for a turn, or left the stop line, where the logged vehicle did not, so gets a
negligible weight. The draws are then resampled ``futures`` (K) times by weight (multinomial); equal
draws are merged, so a sample holds J <= K distinct futures with weights count / K (summing to 1). The
speed and position columns are left out of the likelihood (they add the integral of the same
accelerations over 0.4 s, with their own noise), so the oracle is somewhat wider than the exact posterior.

Futures are the true positions (no tracker noise) at the sample's future steps, in the sample's actor
frame (its logged, noisy pose at t_c). A future that would leave the map before its last point (a faster
driver than the logged one, near the end of an exit road) continues straight along the route's last heading at
its last speed (exit roads are straight, or, with ``curved_arm_probability``, may end on a bend, which that
continuation leaves). The draws come from random streams of their own, never the world's: the M prior draws from
one seeded by (world seed, actor, what is pinned: 0 nothing, 1 the manoeuvre, 2 a lane change), shared by
the samples of one vehicle
(only their weights differ), the resampling from one seeded by (world seed, actor, t_c). So the world's
scenes are untouched (byte-identical with or without the oracle), and the oracle of a sample is
deterministic and does not depend on which other samples are drawn, or in which order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from scgan_zoo.geometry import world_to_actor
from scgan_zoo.scene import DT, VEHICLE_TYPES, Scene
from scgan_zoo.schema import TRACK_DT, TimeLayout
from scgan_zoo.sources.synthetic.config import SyntheticWorldConfig
from scgan_zoo.sources.synthetic.layout import Layout, Transform
from scgan_zoo.sources.synthetic.simulation import Sim, _connector_of, _Traffic, simulated_states
from scgan_zoo.sources.synthetic.traffic import DRAW, GRID, Agent, draw_vehicle, stop_position
from scgan_zoo.sources.synthetic.world import SyntheticWorld, generate_world, simulated_traffic

ACCEL_NOISE_FLOOR = 0.05
"""m/s^2: the least acceleration noise the likelihood assumes (see the module docstring)."""
_CHUNK = 32  # draws per simulated traffic
_STREAM = 0x0AC1E  # first entropy word of the oracle's streams: never one of the world's own seeds' streams
_OPEN, _MANEUVER, _LANE_CHANGE = 0, 1, 2  # what a sample's past pins (0 and 1 as the streams' former False / True)
_connector = _connector_of


@dataclass(frozen=True)
class OracleConfig:
    """How many futures the oracle draws per sample.

    Args:
        futures: K, the resampled draws per sample (J <= K distinct futures are stored, weights count / K).
        candidates: M, the prior draws weighted by the history's likelihood before resampling (more: a
            closer posterior, slower; M >= K).
    """

    futures: int = 32
    candidates: int = 256

    def __post_init__(self) -> None:
        if not isinstance(self.futures, int) or self.futures < 1:
            raise ValueError(f"OracleConfig.futures must be an integer >= 1, got {self.futures!r}")
        if not isinstance(self.candidates, int) or self.candidates < self.futures:
            raise ValueError(f"OracleConfig.candidates must be an integer >= futures = {self.futures}, "
                             f"got {self.candidates!r}")


@dataclass
class OracleFutures:
    """The oracle of one sample.

    Attributes:
        xy_world: ``[J, T, 2]`` distinct futures (world frame, metres) at the sample's future steps.
        weights: ``[J]`` their weights (count / K, summing to 1).
        maneuvers: ``J`` manoeuvres (``"left"``, ``"straight"``, ``"right"``) of the futures' routes.
        on_route: ``[J, T]`` whether each point is still on its route (where the world would still observe
            the vehicle; beyond the end of its exit road it continues straight).
        effective_draws: the importance weights' effective sample size over the M candidates (Kish's).
    """

    xy_world: np.ndarray
    weights: np.ndarray
    maneuvers: list[str]
    on_route: np.ndarray
    effective_draws: float

    def in_actor_frame(self, origin: np.ndarray, heading: float) -> np.ndarray:
        """``[J, T, 2]`` float32 futures in the actor frame of pose (``origin`` [2] world, ``heading`` rad)."""
        return world_to_actor(self.xy_world, np.asarray(origin, dtype=np.float64), float(heading)).astype(np.float32)


class SyntheticOracle:
    """The distribution oracle of the scene of world seed ``seed`` (see the module docstring).

    Args:
        seed: the world seed (`generate_world`'s).
        world: the world's config (the one the scene was generated with).
        config: how many futures per sample.
    """

    def __init__(self, seed: int, world: SyntheticWorldConfig | None = None, config: OracleConfig | None = None) -> None:
        self.seed = int(seed)
        self.world_config = world or SyntheticWorldConfig()
        self.config = config or OracleConfig()
        self.world: SyntheticWorld = generate_world(self.seed, self.world_config)
        _, self.layout, self.agents, self.sim = simulated_traffic(self.seed, self.world_config)
        # Scene track k is agent keep[k] (`generate_world` drops agents never observed; pedestrians follow).
        self.keep = [i for i in range(len(self.agents)) if self.sim.valid[i].any()]
        self._routes: dict[int, Any] = {}
        self._cache: dict[tuple[int, bool], _Draws] = {}
        self._turn_of = {cid: key for key, cid in self.layout.connectors.items()}  # cid -> (arm, lane, manoeuvre)

    @property
    def scene(self) -> Scene:
        """The scene (`generate_world`'s, the one the samples come from)."""
        return self.world.scene

    def futures(self, actor: int, t: int, layout: TimeLayout) -> OracleFutures:
        """The oracle of track ``actor`` (index into the scene's tracks) at step ``t`` for samples of ``layout``."""
        tracks = self.scene.tracks
        if not 0 <= actor < tracks.num_actors or tracks.object_types[actor] not in VEHICLE_TYPES:
            kind = tracks.object_types[actor] if 0 <= actor < tracks.num_actors else "no track"
            raise ValueError(f"SyntheticOracle({self.seed}): actor {actor} is {kind!r}; the oracle draws vehicles "
                             f"({', '.join(VEHICLE_TYPES)}) only")
        history, future = layout.track_offsets(TRACK_DT)
        t0, t_end = t + int(history[0]), t + int(future[-1]) + 1
        target = self.keep[actor]
        if t0 < 0 or t_end > tracks.num_steps or not self.sim.valid[target, t0 : t + 1].all():
            raise ValueError(f"SyntheticOracle({self.seed}): actor {actor} at step {t} needs steps {t0} .. {t_end - 1} "
                             f"of {tracks.num_steps}, observed over its history")
        agent = self.agents[target]
        in_connector = self.sim.s[target, t] >= agent.route.lane_start[_connector(self.layout, agent)]
        change = agent.route.change
        started = change is not None and self.sim.s[target, t] >= change.start
        # in its connector at t_c its path shows the turn (and any lane change); a lane change begun shows itself
        pinned = _MANEUVER if in_connector else _LANE_CHANGE if started else _OPEN
        draws = self._draws(actor, pinned)
        _, accel = draws.rollout(self.sim, t0, t, t + 1)
        w = self._history_weights(accel[:, history - history[0]], tracks.states[actor, t + history, 3], history)
        if pinned == _OPEN:  # a draw whose lane change would have begun by t_c is not of this past
            consistent = draws.change_start > self.sim.s[target, t]
            if consistent.any():
                w = np.where(consistent, w, 0.0)
                w = w / w.sum()

        rng = np.random.default_rng([_STREAM, 1, self.seed, int(actor), int(t)])
        picks, counts = np.unique(rng.choice(len(w), size=self.config.futures, p=w), return_counts=True)
        chosen = _Draws(self.agents, target, [draws.agents[i] for i in picks], self.layout)
        s, _ = chosen.rollout(self.sim, t0, t, t_end)
        xy, on_route = self._positions(chosen.agents, s[:, t + future - t0])
        return OracleFutures(
            xy_world=Transform(self.world.rotation, self.world.center).points(xy),
            weights=(counts / self.config.futures).astype(np.float32),
            maneuvers=[draws.maneuvers[i] for i in picks],
            on_route=on_route,
            effective_draws=float(1.0 / np.sum(w**2)),
        )

    def sample_entries(self, actor: int, t: int, sample: dict[str, Any]) -> dict[str, np.ndarray]:
        """``oracle_futures`` [J, T, 2] and ``oracle_weights`` [J] (float32) for a built sample of track ``actor`` at
        step ``t`` (`scgan_zoo.data.samples.SampleBuilder.build`: its ``meta`` gives the pose and time layout)."""
        meta = sample["meta"]
        if meta.get("scene_id") != self.scene.scene_id:
            raise ValueError(f"SyntheticOracle({self.seed}) is the oracle of {self.scene.scene_id}, not of a sample "
                             f"of {meta.get('scene_id')!r}")
        oracle = self.futures(actor, t, TimeLayout.from_dict(meta["time_layout"]))
        return {"oracle_futures": oracle.in_actor_frame(np.asarray(meta["origin_world"]), meta["heading_world"]),
                "oracle_weights": oracle.weights}

    # ------------------------------------------------------------------------------------------ internals
    def _history_weights(self, accel: np.ndarray, observed: np.ndarray, offsets: np.ndarray) -> np.ndarray:
        """``[M]`` normalised importance weights: the likelihood of the ``observed`` (logged, noisy) accelerations
        [S] at the history's row ``offsets`` [S] given each draw's ``accel`` [M, S] there, under the tracker's
        AR(1) noise (std ``accel_noise``, at least `ACCEL_NOISE_FLOOR`; correlation ``noise_correlation`` per step)."""
        sigma = max(self.world_config.accel_noise, ACCEL_NOISE_FLOOR)
        lag = np.abs(offsets[:, None] - offsets[None, :])
        precision = np.linalg.inv(sigma**2 * self.world_config.noise_correlation ** lag)
        d = accel - observed
        log_lik = -0.5 * np.einsum("mi,ij,mj->m", d, precision, d)
        w = np.exp(log_lik - log_lik.max())
        return w / w.sum()

    def _draws(self, actor: int, pinned: int) -> _Draws:
        """The ``candidates`` prior draws of track ``actor``'s open choices (`draw_vehicle`), with what its past
        fixes kept (``pinned``: `_MANEUVER`, its manoeuvre and lane change too; `_LANE_CHANGE`, its lane change;
        `_OPEN`, neither). Drawn once per actor and ``pinned`` from a stream of (world seed, actor, pinned), so
        the samples of one actor share them (only their weights differ); kept for the actor's samples (they come
        one actor after another)."""
        key = (actor, pinned)
        if key not in self._cache:
            self._cache = {k: v for k, v in self._cache.items() if k[0] == actor}
            target = self.keep[actor]
            orig = self.agents[target]
            arm_k, lane, maneuver = self._turn_of[_connector(self.layout, orig)]
            if orig.lane_change is not None:
                lane = orig.lane_change.from_lane  # it started on the lane it left
            change = DRAW if pinned == _OPEN else orig.lane_change
            rng = np.random.default_rng([_STREAM, 0, self.seed, int(actor), int(pinned)])
            agents = []
            for _ in range(self.config.candidates):
                drawn = draw_vehicle(rng, self.world_config, self.layout, self._routes, self.layout.arms[arm_k], lane,
                                      maneuver=maneuver if pinned == _MANEUVER else None,
                                      bus=orig.object_type == "bus", lane_change=change)
                # whether the stop line holds it is kept, its stop position is on the draw's route: a route with
                # another lane change (or none) reaches the stop line at another arc length
                stop_s = stop_position(drawn.route, orig.length) if math.isfinite(orig.stop_s) else math.nan
                agents.append(replace(drawn, length=orig.length, width=orig.width, lateral_offset=orig.lateral_offset,
                                      stop_s=stop_s))
            self._cache[key] = _Draws(self.agents, target, agents, self.layout)
        return self._cache[key]

    def _positions(self, draws: list[Agent], s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``[J, T, 2]`` local-frame positions of the draws at route positions ``s`` [J, T] (`simulated_states`),
        continued straight past the end of the route, and ``[J, T]`` whether they are still on it."""
        J, T = s.shape
        zeros = np.zeros((J, T))
        states, _ = simulated_states(draws, Sim(s, zeros, zeros, np.ones((J, T), dtype=bool)), self.layout)
        xy = states[..., :2]
        for j, ag in enumerate(draws):
            beyond = np.maximum(s[j] - (len(ag.route.heading) - 1) * GRID, 0.0)  # where `simulated_states` stops
            h = ag.route.heading[-1]
            xy[j] += beyond[:, None] * np.array([math.cos(h), math.sin(h)])
        return xy, s < np.array([ag.route.length for ag in draws])[:, None]

class _Draws:
    """Draws of one target among the replayed traffic: `_Traffic`s of the world's agents followed by up to
    `_CHUNK` draws each (the draws' pairs are wasted work in the car follower's all-pairs step), reset for
    every rollout."""

    def __init__(self, agents: list[Agent], target: int, draws: list[Agent], layout: Layout) -> None:
        self.target, self.agents, self.n = target, draws, len(agents)
        self.maneuvers = [layout.connector_turns[_connector(layout, d)] for d in draws]
        self.change_start = np.array([math.inf if d.route.change is None else d.route.change.start for d in draws])
        self.stop_dwell = agents[target].stop_dwell
        self.stops = bool(np.isfinite(agents[target].stop_s))  # the draws keep it (`SyntheticOracle._draws`)
        self.traffics = []
        for lo in range(0, len(draws), _CHUNK):
            traffic = _Traffic(agents + draws[lo : lo + _CHUNK], layout)
            c = np.arange(self.n, traffic.s.shape[0])
            traffic.not_self[np.ix_(c, c)] = False  # alternatives of one vehicle, not traffic: none leads another
            traffic.waiting[:] = False  # nobody enters: the replay says who is there
            self.traffics.append(traffic)

    def rollout(self, sim: Sim, t0: int, t_c: int, t_end: int) -> tuple[np.ndarray, np.ndarray]:
        """Run the draws from step ``t0`` to ``t_end`` (exclusive) among the world's traffic replayed from ``sim``,
        with the target's logged state forced on them up to ``t_c``; returns their route positions (before each
        step) and the accelerations of each step, ``[M, t_end - t0]`` each."""
        N, target = self.n, self.target
        timer = float(sim.stop_timer[target, t0])
        # still to stop, or stopped there; never where no stop line holds it (it rolled through: NaN ``stop_s``,
        # whose NaN gap would void every other hold, a yield's or a lane change's), whatever its dwell (0 at a red
        # light alone, which a timer of 0 would meet)
        applies = self.stops and (bool(sim.stopping[target, t0]) or timer >= self.stop_dwell)
        s_out, a_out = [], []
        for traffic in self.traffics:
            c = slice(N, None)
            traffic.stop_timer[c] = timer
            # (as the state before step t0: the release check of step t0 - 1, at its time)
            held = (t0 - 1) * DT < traffic.release_time[c]
            traffic.stopping[c] = applies & ((timer < traffic.stop_dwell[c]) | held)
            traffic.committed[c] = sim.committed[target, t0]  # a left turner already on its way through stays so
            traffic.active[c] = True
            s_part, a_part = np.empty((traffic.s.shape[0] - N, t_end - t0)), np.empty((traffic.s.shape[0] - N, t_end - t0))
            for k, step in enumerate(range(t0, t_end)):
                traffic.s[:N], traffic.v[:N] = sim.s[:, step], sim.v[:, step]
                traffic.active[:N] = sim.valid[:, step]
                traffic.stopping[:N], traffic.committed[:N] = sim.stopping[:, step], sim.committed[:, step]
                traffic.accel[:N] = sim.a[:, step - 1] if step > 0 else 0.0
                traffic.active[target] = False  # the draws take its place
                if step <= t_c:  # (the last step's acceleration too: an oncoming vehicle's yield rule reads it,
                    # and it would be the previous rollout's at t0)
                    traffic.s[c], traffic.v[c] = sim.s[target, step], sim.v[target, step]
                    traffic.accel[c] = traffic.accel[target]
                s_part[:, k] = traffic.s[c]
                a_part[:, k] = traffic.step(step * DT)[c]
            s_out.append(s_part)
            a_out.append(a_part)
        return np.concatenate(s_out), np.concatenate(a_out)
