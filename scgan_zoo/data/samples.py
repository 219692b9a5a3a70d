"""Per-actor samples from a `Scene`: which (actor, time) pairs qualify, and everything one contains.

The output of `SampleBuilder.build` is a plain dict of numpy arrays / shapely geometry / metadata
with the schema of `scgan_zoo.schema` (before encoding into shard bytes).

Eligibility (documented rule): an actor of a type in ``SampleConfig.target_types`` at step ``t`` is
a target when it is observed at every history step and every future point of the sample's
`TimeLayout` (the paper's: ``t-4 .. t`` and ``t+5, t+10, .., t+40`` on 10 Hz tracks), and it *moves*: its maximum speed over those steps is at least
``SampleConfig.min_speed`` (m/s); and its track category is at least
``SampleConfig.min_track_category`` (Argoverse 2 scored/focal modes). ``time_stride`` keeps every
n-th such ``t`` of each actor. This is ``SampleConfig.target_rule = "moving"``.

The benchmark rule (``target_rule = "benchmark"``, Argoverse 2's ``--targets focal`` / ``scored``) makes one
sample per target track at ``SampleConfig.benchmark_step`` (t_c = 49: the last of the 50 observed steps),
whatever its type and speed: the scene's focal track (``Scene.focal_track_id``, else the one track of
category 3) with ``min_track_category = 3``, every track of category >= 2 (scored and focal) with 2. The
history is what is observed of it, the future too: points past the scene's end (the test split's 50-step
scenarios) or unobserved have ``future_valid`` False. A target not observed at t_c, or a scene shorter than
t_c, is an error naming the scene (the challenge needs every such track predicted).
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np

from scgan_zoo.geometry import HEADING, V, X, Y, states_to_actor_frame, world_to_actor
from scgan_zoo.render.distance_field import drivable_field
from scgan_zoo.render.drivable import DrivableRegionFinder, to_actor_frame
from scgan_zoo.render.scene_raster import SceneRasterizer
from scgan_zoo.scene import Scene
from scgan_zoo.schema import SampleConfig


def track_offsets(scene: Scene, config: SampleConfig) -> tuple[np.ndarray, np.ndarray]:
    """The history and future offsets of the config's `TimeLayout` in rows of the scene's tracks."""
    dts = np.diff(scene.timestamps)
    track_dt = float(np.median(dts)) if len(dts) else config.time_layout.history_dt
    return config.time_layout.track_offsets(track_dt)


def eligible_targets(scene: Scene, config: SampleConfig, time_stride: int = 1) -> list[tuple[int, int]]:
    """``(actor_index, t)`` pairs that become samples, in a deterministic order (the module's rules)."""
    if config.target_rule == "benchmark":
        return benchmark_targets(scene, config)
    config.eligibility()  # a clear error for an unknown rule
    tracks = scene.tracks
    T = tracks.num_steps
    history_offsets, future_offsets = track_offsets(scene, config)
    lo, hi = -history_offsets[0], T - future_offsets[-1]
    if hi <= lo:
        return []
    offsets = np.concatenate([history_offsets, future_offsets])
    ts = np.arange(lo, hi)
    out: list[tuple[int, int]] = []
    types = set(config.target_types)
    for i in range(tracks.num_actors):
        if tracks.object_types[i] not in types or tracks.categories[i] < config.min_track_category:
            continue
        idx = ts[:, None] + offsets[None, :]  # [nt, S + T]
        ok = tracks.valid[i][idx].all(axis=1)
        ok &= tracks.states[i, :, V][idx].max(axis=1) >= config.min_speed
        out.extend((i, int(t)) for t in ts[ok][::time_stride])
    return out


def benchmark_targets(scene: Scene, config: SampleConfig) -> list[tuple[int, int]]:
    """The benchmark rule's ``(actor_index, benchmark_step)`` pairs (module docstring), tracks in scene order."""
    tracks, t = scene.tracks, int(config.benchmark_step)
    history_offsets, _ = track_offsets(scene, config)
    if t >= tracks.num_steps:
        raise ValueError(f"scene {scene.scene_id}: {tracks.num_steps} steps, so no benchmark step {t} (t_c)")
    if t + history_offsets[0] < 0:
        raise ValueError(f"scene {scene.scene_id}: the layout's history reaches {-history_offsets[0]} steps back from "
                         f"the benchmark step {t}, before the scenario starts")
    if config.min_track_category >= 3:
        if scene.focal_track_id is not None and scene.focal_track_id in tracks.ids:
            actors = [tracks.ids.index(scene.focal_track_id)]
        else:
            actors = [int(i) for i in np.flatnonzero(tracks.categories >= 3)]
            if len(actors) != 1:
                raise ValueError(f"scene {scene.scene_id}: {len(actors)} tracks of category 3 (focal) and no "
                                 "focal_track_id; the focal rule needs exactly one")
    else:
        actors = [int(i) for i in np.flatnonzero(tracks.categories >= config.min_track_category)]
    unobserved = [tracks.ids[i] for i in actors if not tracks.valid[i, t]]
    if unobserved:
        raise ValueError(f"scene {scene.scene_id}: target track(s) {unobserved} not observed at the benchmark step {t}")
    return [(i, t) for i in actors]


def sample_meta(
    scene: Scene, actor: int, t: int, origin: np.ndarray, heading: float, config: SampleConfig, drivable_status: str
) -> dict[str, Any]:
    """A sample's ``meta`` entry: where it comes from (scene, actor, time step), its actor frame in the world
    (``origin_world`` in m, ``heading_world`` in rad), the raster / field geometry and the time layout."""
    tracks = scene.tracks
    return {
        "source": scene.source,
        "scene_id": scene.scene_id,
        "actor_id": tracks.ids[actor],
        "object_type": tracks.object_types[actor],
        "timestep": int(t),
        "timestamp": float(scene.timestamps[t]),
        "city": scene.city,
        "origin_world": [float(origin[0]), float(origin[1])],
        "heading_world": float(heading),
        "raster_geometry": config.raster.to_dict(),
        "drivable_dist_geometry": config.drivable_field.to_dict(),
        "drivable_status": drivable_status,
        "time_layout": config.time_layout.to_dict(),
    }


class SampleBuilder:
    """Builds samples of one scene; per-scene precomputation (raster layers, lane polygons) is shared."""

    def __init__(self, scene: Scene, config: SampleConfig) -> None:
        self.scene = scene
        self.config = config
        self.rasterizer = SceneRasterizer(scene, config.raster, fade=config.history_fade)
        self.region_finder = DrivableRegionFinder(scene.map)
        self.history_offsets, self.future_offsets = track_offsets(scene, config)

    def __iter__(self) -> Iterator[dict[str, Any]]:
        for actor, t in eligible_targets(self.scene, self.config):
            yield self.build(actor, t)

    def build(self, actor: int, t: int, metric_data: bool = True) -> dict[str, Any]:
        """One sample of ``actor`` (index into the scene's tracks) at step ``t``; ``metric_data=False`` leaves
        out what only the off-road metrics read (the drivable region and its distance field: most of a
        sample's bytes and build time), with ``meta["drivable_status"] = "not_written"``."""
        cfg, tracks = self.config, self.scene.tracks
        state = tracks.states[actor, t]
        origin, heading = state[[X, Y]], float(state[HEADING])

        hist_idx = t + self.history_offsets
        history = states_to_actor_frame(tracks.states[actor, hist_idx], origin, heading)
        history_valid = tracks.valid[actor, hist_idx]
        history[~history_valid] = 0.0

        fut_idx = t + self.future_offsets
        fut_idx_clipped = np.minimum(fut_idx, tracks.num_steps - 1)
        future_valid = (fut_idx < tracks.num_steps) & tracks.valid[actor, fut_idx_clipped]
        future = world_to_actor(tracks.states[actor, fut_idx_clipped][:, [X, Y]], origin, heading)
        future[~future_valid] = 0.0

        neighbors, neighbors_valid = self._neighbors(actor, t, origin, heading)

        drivable: dict[str, Any] = {}
        status = "not_written"
        if metric_data:
            region, status = self.region_finder.region(origin, heading, float(state[V]))
            region_actor = to_actor_frame(region, origin, heading)
            drivable = {"drivable": region_actor, **drivable_field(region_actor, cfg.drivable_field).sample_entries()}

        meta = sample_meta(self.scene, actor, t, origin, heading, cfg, status)
        return {
            "raster": self.rasterizer.render(actor, t),
            "history": history.astype(np.float32),
            "history_valid": history_valid.copy(),
            "future": future.astype(np.float32),
            "future_valid": future_valid,
            "neighbors": neighbors,
            "neighbors_valid": neighbors_valid,
            **drivable,
            "meta": meta,
        }

    def _neighbors(self, actor: int, t: int, origin: np.ndarray, heading: float) -> tuple[np.ndarray, np.ndarray]:
        """Histories of the ``max_neighbors`` nearest other actors observed at ``t`` within the radius."""
        cfg, tracks = self.config, self.scene.tracks
        n_max = cfg.max_neighbors
        S = len(self.history_offsets)
        out = np.zeros((n_max, S, 6), dtype=np.float32)
        valid = np.zeros((n_max, S), dtype=bool)
        if n_max == 0:
            return out, valid
        d = np.linalg.norm(tracks.states[:, t, [X, Y]] - origin, axis=1)
        cand = np.flatnonzero(tracks.valid[:, t] & (d <= cfg.neighbor_radius))
        cand = cand[cand != actor]
        cand = cand[np.argsort(d[cand], kind="stable")][:n_max]
        if cand.size:
            hist_idx = t + self.history_offsets
            states = states_to_actor_frame(tracks.states[cand][:, hist_idx], origin, heading)
            v = tracks.valid[cand][:, hist_idx]
            states[~v] = 0.0
            out[: cand.size] = states
            valid[: cand.size] = v
        return out, valid
