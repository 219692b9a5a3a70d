"""The shard sample schema: keys, shapes, dtypes and the version, in one place.

A sample is one (target actor, current time t_c). Everything is in the target's actor frame at t_c
(see `scgan_zoo.geometry`). Time indexing: the dataset's `TimeLayout` (S history rows, oldest first,
the last row is "now"; T future points); the paper's, on 10 Hz tracks: history = steps t_c-4 .. t_c,
future = steps t_c+5, t_c+10, ..., t_c+40 (2 Hz, 0.5 s .. 4 s).

==============================  =========  =======  ==================================================
key (in the tar)                shape      dtype    meaning
==============================  =========  =======  ==================================================
``raster.png``                  [H, W, 3]  uint8    RGB scene raster (`render.scene_raster`)
``history.npy``                 [S, 6]     float32  target states [x, y, v, a, heading, heading_rate]
``history_valid.npy``           [S]        bool     observed flags of the history steps
``future.npy``                  [T, 2]     float32  ground-truth future positions (x, y)
``future_valid.npy``            [T]        bool     observed flags of the future points
``neighbors.npy``               [N, S, 6]  float32  nearest other actors' histories, same frame/layout
``neighbors_valid.npy``         [N, S]     bool     their observed flags (all False = padding row)
``drivable.wkb``                bytes      -        shapely WKB of the drivable region (actor frame)
``drivable_dist.npy``           [Hd, Wd]   float16  signed distance (m) to the region, < 0 inside
``drivable_kink_cells.npy``     [Nk]       int32    field cells where bilinear lookup is unreliable
``drivable_kink_segments.npy``  [Nk, 4]    int16    segment nearest to each corner (rows below)
``drivable_segments.npy``       [S, 9]     float32  boundary segments, see `SEGMENT_COLUMNS`
``meta.json``                   dict       -        see `META_FIELDS`
``oracle_futures.npy``          [J, T, 2]  float32  the distribution oracle (optional, see `ORACLE_KEYS`)
``oracle_weights.npy``          [J]        float32  its weights, >= 0 (0 = padding)
==============================  =========  =======  ==================================================

Headings in ``history``/``neighbors`` are relative to the target's heading at t_c. ``N`` is
``SampleConfig.max_neighbors`` (nearest first, padded with zeros). The distance field's own
`RasterGeometry` is stored in ``meta.json`` under ``drivable_dist_geometry``. The kink cells
(flat index ``row * Wd + col`` of the cell's top-left centre, sorted) and the segments make the fast
off-road lookup exact where interpolating the field is not (`render.distance_field`); the segment
index dtype is int32 when the segment table has more than 32767 rows (segments plus two per ring).
A kink cell stored with -1 rows is left to the exact path.

In a collated batch (`scgan_zoo.batch.Batch`, made by `Batch.from_dict` from these keys without
their extension) the arrays become tensors with a leading batch dimension: ``raster`` uint8
[B, 3, H, W] (float32 in [0, 1] after `Batch.to_float`), ``drivable_dist`` float16 (float32 after it),
``drivable`` a list of WKB bytes and ``meta`` a list of dicts. The kink cells become an index map
``drivable_kink_index`` [B, Hd, Wd] (int16, int32 beyond 32766 kink cells): at a kink cell's
top-left centre its row in ``drivable_kink_segments`` int32 [B, 1 + Nk, 4] (row 0 is unused;
[B, 2, 1] when no sample has kink cells), else 0; ``drivable_kink_segments`` and
``drivable_segments`` float32 [B, S, 9] are zero-padded to the batch maximum (at least one row).
``oracle_futures`` [B, J, T, 2] and ``oracle_weights`` [B, J] keep their names.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from scgan_zoo.geometry import RasterGeometry

SCHEMA_CHANGES = {
    2: "kink cells and boundary segments of the drivable field",
    3: "the synthetic world's val/test samples carry the distribution oracle (ORACLE_KEYS)",
}
"""What each schema version added."""
SCHEMA_VERSION = 3
READABLE_SCHEMA_VERSIONS = (2, 3)
"""Schema versions this code reads: a version-2 dataset is a version-3 one without the oracle keys."""

HISTORY_STEPS = 5  # now and 0.4 s back at 10 Hz
FUTURE_STRIDE = 5  # 10 Hz track steps between future points (2 Hz)
FUTURE_STEPS = 8  # 0.5 s .. 4 s
STATE_DIM = 6

TRACK_DT = 0.1  # s between the rows of the 10 Hz tracks of the built-in sources


@dataclass(frozen=True)
class TimeLayout:
    """Which instants a sample holds: ``history_steps`` states ``history_dt`` apart, the last at the current
    time t_c, and ``future_steps`` points ``future_dt`` apart after it (seconds).

    A property of a dataset (its manifest, every sample's ``meta``, `scgan_zoo.batch.Batch.time_layout`)
    and of each model (its ``time_layout`` argument); a task refuses data of another layout.

    >>> PAPER_LAYOUT
    TimeLayout(history_steps=5, history_dt=0.1, future_steps=8, future_dt=0.5)
    >>> ETH_UCY_LAYOUT.future_times()[-1]  # 12 points 0.4 s apart
    4.8
    """

    history_steps: int = HISTORY_STEPS
    history_dt: float = TRACK_DT
    future_steps: int = FUTURE_STEPS
    future_dt: float = FUTURE_STRIDE * TRACK_DT

    def __post_init__(self) -> None:
        for name in ("history_steps", "future_steps"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ValueError(f"TimeLayout.{name} must be an integer >= 1, got {v!r}")
        for name in ("history_dt", "future_dt"):
            if not getattr(self, name) > 0:
                raise ValueError(f"TimeLayout.{name} must be > 0 seconds, got {getattr(self, name)}")

    def __str__(self) -> str:
        return (f"{self.history_steps} past states {self.history_dt:g} s apart, "
                f"{self.future_steps} future points {self.future_dt:g} s apart")

    def history_times(self) -> list[float]:
        """Times of the history rows relative to t_c, oldest first, the last 0 (s)."""
        return [round((k - (self.history_steps - 1)) * self.history_dt, 9) for k in range(self.history_steps)]

    def future_times(self) -> list[float]:
        """Times of the future points after t_c (s)."""
        return [round((k + 1) * self.future_dt, 9) for k in range(self.future_steps)]

    def track_offsets(self, track_dt: float = TRACK_DT) -> tuple[np.ndarray, np.ndarray]:
        """History and future offsets in rows of tracks sampled every ``track_dt`` s: ``([S], [T])``.

        Raises ``ValueError`` unless both spacings are whole multiples of ``track_dt``.
        """
        strides = []
        for name in ("history_dt", "future_dt"):
            k = getattr(self, name) / track_dt
            if abs(k - round(k)) > 1e-6 or round(k) < 1:
                raise ValueError(f"TimeLayout.{name} = {getattr(self, name)} s is not a multiple of the tracks' "
                                 f"{track_dt} s")
            strides.append(int(round(k)))
        h, f = strides
        return h * np.arange(-(self.history_steps - 1), 1), f * np.arange(1, self.future_steps + 1)

    def to_dict(self) -> dict[str, Any]:
        return {"history_steps": self.history_steps, "history_dt": self.history_dt,
                "future_steps": self.future_steps, "future_dt": self.future_dt}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> TimeLayout:
        try:
            return cls(int(d["history_steps"]), float(d["history_dt"]), int(d["future_steps"]), float(d["future_dt"]))
        except (KeyError, TypeError) as e:
            raise ValueError(f"not a time layout: {d!r} ({e})") from e


PAPER_LAYOUT = TimeLayout()
"""The paper's: 5 states at 10 Hz (0.4 s back + now), 8 points at 2 Hz (0.5 .. 4 s)."""
ETH_UCY_LAYOUT = TimeLayout(history_steps=8, history_dt=0.4, future_steps=12, future_dt=0.4)
"""The ETH/UCY benchmark's (Social-GAN): 8 observed (3.2 s), 12 predicted (4.8 s), 2.5 Hz."""
AV2_BENCHMARK_LAYOUT = TimeLayout(history_steps=50, history_dt=0.1, future_steps=60, future_dt=0.1)
"""The Argoverse 2 motion-forecasting benchmark's: 5 s of history, 6 s of future at 10 Hz."""
INTERACTION_LAYOUT = TimeLayout(history_steps=10, history_dt=0.1, future_steps=30, future_dt=0.1)
"""The INTERPRET challenge's (INTERACTION dataset): 1 s of history (10 states), 3 s of future at 10 Hz."""


KEYS = (
    "raster.png",
    "history.npy",
    "history_valid.npy",
    "future.npy",
    "future_valid.npy",
    "neighbors.npy",
    "neighbors_valid.npy",
    "drivable.wkb",
    "drivable_dist.npy",
    "drivable_kink_cells.npy",
    "drivable_kink_segments.npy",
    "drivable_segments.npy",
    "meta.json",
)

METRIC_KEYS = (
    "drivable.wkb",
    "drivable_dist.npy",
    "drivable_kink_cells.npy",
    "drivable_kink_segments.npy",
    "drivable_segments.npy",
)
"""Keys only the off-road metrics read: training batches leave them undecoded (see `TRAINING_KEYS`)."""
TRAINING_KEYS = tuple(k for k in KEYS if k not in METRIC_KEYS)
"""Keys a training batch needs: the models' inputs, the ground truth and ``meta.json``."""

ORACLE_KEYS = ("oracle_futures.npy", "oracle_weights.npy")
"""The distribution oracle: J futures the world could have produced from the sample's past and their weights
(`scgan_zoo.batch.Batch.oracle_futures`); only in data that has it (the synthetic world's val/test samples,
`scgan_zoo.sources.synthetic.oracle`), so not among `KEYS`: readers decode them where a sample has them."""

META_FIELDS = (
    "source",  # "synthetic" | "av2" | ...
    "scene_id",
    "actor_id",
    "object_type",
    "timestep",  # index t_c into the scene's track grid
    "timestamp",  # seconds, scene clock
    "city",
    "origin_world",  # [x, y] of the actor at t_c, world frame
    "heading_world",  # heading at t_c, world frame (rad)
    "raster_geometry",  # RasterGeometry.to_dict()
    "drivable_dist_geometry",  # RasterGeometry.to_dict() of drivable_dist.npy
    "drivable_status",  # how the region was found (see render.drivable)
    "time_layout",  # TimeLayout.to_dict() (absent in datasets written before it: the paper's layout)
)


SEGMENT_COLUMNS = ("ax", "ay", "dx", "dy", "inv_len2", "nax", "nay", "nbx", "nby")
"""Columns of ``drivable_segments.npy``: the oriented boundary segment from ``a`` to ``a + d`` (region
on its left), ``1 / |d|^2``, and the vertex pseudo-normals at ``a`` and ``a + d`` (actor-frame metres;
see `scgan_zoo.render.distance_field`)."""


def check_drivable_arrays(sample: Mapping[str, Any]) -> None:
    """Raise ``ValueError`` naming the key unless a decoded sample's kink arrays fit its field and table.

    ``drivable_kink_cells`` [Nk] must index cells of ``drivable_dist`` [Hd, Wd]; ``drivable_kink_segments``
    [Nk, C] must hold, per row, either all -1 (exact path) or rows 1 .. S - 2 of ``drivable_segments``
    [S, 9] (a row and its ring neighbours stay inside this sample's table: in a batch, anything else
    would read another sample's segments).
    """
    field_shape = np.shape(sample["drivable_dist"])
    if len(field_shape) != 2:
        raise ValueError(f"drivable_dist must be [Hd, Wd], got {field_shape}")
    n_cells = field_shape[0] * field_shape[1]
    c, k, g = (np.asarray(sample[key]) for key in ("drivable_kink_cells", "drivable_kink_segments", "drivable_segments"))
    ncol = len(SEGMENT_COLUMNS)
    shapes_ok = c.ndim == 1 and k.ndim == 2 and len(k) == len(c) and g.ndim == 2 and g.shape[1] == ncol
    if not shapes_ok or (len(c) and (c.min() < 0 or c.max() >= n_cells)):
        raise ValueError(
            f"drivable_kink_cells {c.shape}, drivable_kink_segments {k.shape} and drivable_segments {g.shape} must "
            f"be [Nk] (cells in [0, {n_cells})), [Nk, C] and [S, {ncol}]"
        )
    outside = np.flatnonzero((k < 1) | (k > len(g) - 2)) // max(1, k.shape[1])  # rows with a value off the table
    if not (k[outside] == -1).all():  # (row reductions over 4 columns are ~10x slower in numpy)
        raise ValueError(
            f"drivable_kink_segments must hold, per row, either all -1 (exact path) or rows of drivable_segments "
            f"in [1, {len(g) - 2}] (got values in [{k.min()}, {k.max()}])"
        )


ARRAY_DTYPES: dict[str, tuple[str, ...]] = {
    "history": ("float32",), "history_valid": ("bool",), "future": ("float32",), "future_valid": ("bool",),
    "neighbors": ("float32",), "neighbors_valid": ("bool",), "drivable_dist": ("float16",),
    "drivable_kink_cells": ("int32",), "drivable_kink_segments": ("int16", "int32"), "drivable_segments": ("float32",),
    "oracle_futures": ("float32",), "oracle_weights": ("float32",),
}
"""The dtypes each decoded ``.npy`` array may have (key without its extension)."""


@dataclass(frozen=True)
class SampleShapes:
    """The shapes every sample of one dataset shares: ``None`` where unknown (no manifest to say it).

    ``history_steps`` / ``future_steps`` are the schema's; the rest comes from the manifest's sample
    config (`from_manifest`). `check_sample_arrays` holds every sample to it, so that one wrong sample is
    skipped on its own instead of breaking the batch it would be stacked into.
    """

    history_steps: int = HISTORY_STEPS
    future_steps: int = FUTURE_STEPS
    max_neighbors: int | None = None
    raster_hw: tuple[int, int] | None = None
    field_hw: tuple[int, int] | None = None

    @classmethod
    def from_manifest(cls, manifest: Mapping[str, Any]) -> SampleShapes:
        sample = (manifest.get("write_config") or {}).get("sample") or {}
        raster, fld = sample.get("raster"), sample.get("drivable_field")
        layout = TimeLayout.from_dict(sample["time_layout"]) if sample.get("time_layout") else PAPER_LAYOUT
        return cls(
            history_steps=layout.history_steps,
            future_steps=layout.future_steps,
            max_neighbors=sample.get("max_neighbors"),
            raster_hw=(int(raster["height"]), int(raster["width"])) if raster else None,
            field_hw=(int(fld["height"]), int(fld["width"])) if fld else None,
        )


def check_sample_arrays(sample: Mapping[str, Any], shapes: SampleShapes | None = None) -> None:
    """Raise ``ValueError`` naming the key unless a decoded sample's arrays have the schema's dtypes and
    shapes (those of ``shapes`` where it knows them) and hold only finite values.

    Checks the keys present (a training sample lacks the metric keys); the kink arrays' indices are
    `check_drivable_arrays`'s.
    """
    layout = shapes or SampleShapes()
    for key, dtypes in ARRAY_DTYPES.items():
        if key not in sample:
            continue
        a = np.asarray(sample[key])
        if a.dtype.name not in dtypes:
            raise ValueError(f"{key}.npy: dtype {a.dtype.name}, expected {' or '.join(dtypes)}")
        if a.dtype.kind == "f":
            # An empty drivable region is stored as a field of +inf (its actor is left out of the off-road
            # metrics); NaN, -inf, and infinities anywhere else are corruption.
            bad = np.isnan(a) if key == "drivable_dist" else ~np.isfinite(a)
            if key == "drivable_dist" and not bad.any() and np.isinf(a).any() and not np.isposinf(a).all():
                bad = np.isinf(a)
            if bad.any():
                raise ValueError(f"{key}.npy: {int(bad.sum())} non-finite values (NaN or inf)")
    S, T, N = layout.history_steps, layout.future_steps, layout.max_neighbors
    expected: dict[str, tuple[int | None, ...]] = {
        "history": (S, STATE_DIM), "history_valid": (S,), "future": (T, 2), "future_valid": (T,),
        "neighbors": (N, S, STATE_DIM), "neighbors_valid": (N, S),
        "drivable_dist": layout.field_hw or (None, None),
        "oracle_futures": (None, T, 2),
    }
    if "raster" in sample:
        expected["raster"] = (*(layout.raster_hw or (None, None)), 3)
    if "neighbors" in sample and N is None:  # the two neighbour arrays must at least agree
        expected["neighbors_valid"] = (np.shape(sample["neighbors"])[0], S)
    if "oracle_futures" in sample or "oracle_weights" in sample:
        if "oracle_futures" not in sample or "oracle_weights" not in sample:
            raise ValueError("oracle_futures.npy and oracle_weights.npy come together")
        if np.ndim(sample["oracle_futures"]) != 3 or np.shape(sample["oracle_futures"])[0] < 1:
            raise ValueError(f"oracle_futures.npy: shape {list(np.shape(sample['oracle_futures']))}, expected [J >= 1, {T}, 2]")
        expected["oracle_weights"] = (np.shape(sample["oracle_futures"])[0],)
        if (np.asarray(sample["oracle_weights"]) < 0).any():
            raise ValueError("oracle_weights.npy: negative weights")
    for key, shape in expected.items():
        if key not in sample:
            continue
        got = np.shape(sample[key])
        if len(got) != len(shape) or any(w is not None and g != w for g, w in zip(got, shape, strict=True)):
            want = "[" + ", ".join("*" if w is None else str(w) for w in shape) + "]"
            ext = ".png" if key == "raster" else ".npy"
            raise ValueError(f"{key}{ext}: shape {list(got)}, expected {want}")


def default_drivable_field() -> RasterGeometry:
    """Distance-field grid: 100 m ahead, 50 m behind, 50 m to each side, 0.5 m cells."""
    return RasterGeometry(height=300, width=200, resolution=0.5, origin=(100, 100))


@dataclass
class SampleConfig:
    """What a sample contains; recorded in each shard folder's manifest."""

    raster: RasterGeometry = field(default_factory=RasterGeometry)
    drivable_field: RasterGeometry = field(default_factory=default_drivable_field)
    max_neighbors: int = 16
    neighbor_radius: float = 50.0  # metres from the target at t_c
    min_speed: float = 1.0  # m/s: a target must move (max speed over history+future above this)
    target_types: tuple[str, ...] = ("vehicle", "bus")
    min_track_category: int = 0  # Argoverse 2 track category: 2 = scored and focal only, 3 = focal only
    history_fade: bool = True  # draw past footprints with fading shades
    time_layout: TimeLayout = PAPER_LAYOUT  # which instants a sample holds
    # "moving": every (actor, t) of a target type that moves and is observed at every instant of the layout;
    # "benchmark": one sample per focal (min_track_category 3) or scored (2) track at `benchmark_step`, of any
    # type and speed, its future as far as it is observed (`scgan_zoo.data.samples.eligible_targets`)
    target_rule: str = "moving"
    benchmark_step: int = 49  # t_c of the "benchmark" rule: Argoverse 2's last observed step (50 observed)

    def eligibility(self) -> dict[str, Any]:
        """Which (actor, t) pairs this config makes samples of, as the manifest records it per split."""
        if self.target_rule not in ("moving", "benchmark"):
            raise ValueError(f"SampleConfig.target_rule must be 'moving' or 'benchmark', got {self.target_rule!r}")
        return eligibility_of({"target_rule": self.target_rule, "min_track_category": self.min_track_category,
                               "benchmark_step": self.benchmark_step, "target_types": list(self.target_types),
                               "min_speed": self.min_speed})


def eligibility_of(sample: Mapping[str, Any]) -> dict[str, Any]:
    """`SampleConfig.eligibility` from a manifest's ``write_config.sample`` dict; a manifest written before
    the rule was recorded is of the "moving" rule (the only one there was)."""
    rule = sample.get("target_rule", "moving")
    if rule == "benchmark":
        return {"rule": "benchmark", "targets": "focal" if int(sample.get("min_track_category", 0)) >= 3 else "scored",
                "step": int(sample.get("benchmark_step", 49))}
    return {"rule": "moving", "target_types": list(sample.get("target_types", ["vehicle", "bus"])),
            "min_speed": float(sample.get("min_speed", 1.0)), "min_track_category": int(sample.get("min_track_category", 0))}
