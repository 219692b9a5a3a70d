"""`Batch`: the one typed, validated batch every model, metric and task reads.

The datamodule builds it once, in collate (`scgan_zoo.data.stream.collate`); a batch of your own
is ``Batch(history=..., history_valid=..., ...)`` or `Batch.from_dict` over the collated schema keys
(`scgan_zoo.schema`). Shapes are checked when it is made, so consumers read attributes and only
say which optional fields they need (`Batch.require`). Everything is in the target actor's frame at
``t_c`` (metres, seconds, radians; see `scgan_zoo.geometry`).

=====================  ===============  =======================================================
field                  shape            meaning
=====================  ===============  =======================================================
``history``            [B, S, 6] f32    past states x, y (m), v (m/s), a (m/s^2), heading (rad),
                                        heading rate (rad/s); oldest first, the last row is t_c
``history_valid``      [B, S] bool      observed flags of the history rows
``future``             [B, T, 2] f32    ground-truth future positions (m)
``future_valid``       [B, T] bool      observed flags of the future points
``raster``             [B, C, H, W]     scene raster: uint8 in [0, 255] from the loader, float32 in [0, 1]
                                        after `to_float`; models read it through `scene_raster`
``neighbors``          [B, N, S, 6]     the nearest other actors' histories, same layout
``neighbors_valid``    [B, N, S] bool   their observed flags (all False = padding row)
``raster_geometry``    RasterGeometry   the raster's pixel <-> actor-frame mapping
``time_layout``        TimeLayout       which instants ``history`` and ``future`` hold
``drivable``           DrivableRegions  per-actor drivable regions for the off-road metrics
``oracle_futures``     [B, J, T, 2] f32 the distribution oracle: J futures the world could have
                                        produced from the same past (``future``'s T points)
``oracle_weights``     [B, J] f32       their weights, >= 0 (0 = padding; the metrics normalise
                                        them per actor)
``meta``               B dicts          `scgan_zoo.schema.META_FIELDS` (ids, world pose, ...)
=====================  ===============  =======================================================

Every field but ``meta`` may be None (a training batch has no ``drivable``; a batch to predict on
needs no ``future``; only data with the oracle, the synthetic world's val/test samples, has
``oracle_*``). ``future_valid`` defaults to all True when ``future`` is given. The oracle's values
(finite, weights >= 0) are checked where the batch is made on the CPU, not again on a device (that
would wait for the device).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import torch
from torch import Tensor

from scgan_zoo.geometry import RasterGeometry
from scgan_zoo.schema import SEGMENT_COLUMNS, TimeLayout

REFINEMENT_KEYS = ("drivable_kink_index", "drivable_kink_segments", "drivable_segments")
"""The flat collated keys `Batch.from_dict` gathers into a `BoundaryRefinement`."""
REGION_KEYS = ("drivable", "drivable_dist", *REFINEMENT_KEYS)
"""The flat collated keys `Batch.from_dict` gathers into `DrivableRegions`."""


def _shape(x: Any) -> Any:
    return tuple(x.shape) if isinstance(x, Tensor) else type(x).__name__


def _check(name: str, x: Any, want: Sequence[int | None]) -> None:
    """Raise ``ValueError`` naming the field unless ``x`` is a tensor of shape ``want`` (None = any size)."""
    ok = isinstance(x, Tensor) and x.ndim == len(want) and all(w is None or s == w for s, w in zip(x.shape, want, strict=True))
    if not ok:
        text = ", ".join("*" if w is None else str(w) for w in want)
        raise ValueError(f"Batch.{name} must be a tensor [{text}], got {_shape(x)}")


def raster_to_float(raster: Tensor) -> Tensor:
    """A scene raster as float in [0, 1]: uint8 ``[0, 255]`` is divided by 255, a floating one is returned as is.

    >>> raster_to_float(torch.tensor([0, 51, 255], dtype=torch.uint8))
    tensor([0.0000, 0.2000, 1.0000])
    """
    return raster.float().div_(255.0) if raster.dtype == torch.uint8 else raster


def _as_bool(x: Tensor | None) -> Tensor | None:
    return x if x is None or x.dtype == torch.bool else x.bool()


def shared_meta_value(
    metas: Sequence[Mapping[str, Any]], key: str, parse: Callable[[Any], Any] = RasterGeometry.from_dict
) -> Any:
    """The value stored under ``key`` in every sample's ``meta``, parsed (a `RasterGeometry` by default;
    None if in none of them).

    Raises ``ValueError`` naming the sample when it is missing from some, malformed, or not the same for all.
    """
    dicts = [m.get(key) for m in metas]
    if all(d is None for d in dicts):
        return None
    if any(d is None for d in dicts):
        raise ValueError(f'Batch.meta: "{key}" is missing for some samples')
    geometries = set()
    for i, d in enumerate(dicts):
        try:
            geometries.add(parse(d))
        except ValueError as e:
            raise ValueError(f'Batch.meta[{i}]["{key}"]: {e}') from e
    if len(geometries) > 1:
        raise ValueError(
            f'Batch.meta: samples have different "{key}" values {sorted(map(str, geometries))}; '
            "a batch must share one"
        )
    return geometries.pop()


def _move(value: Any, fn: Any) -> Any:
    return fn(value) if isinstance(value, Tensor) else value


def _unchecked_copy(obj: Any, changes: Mapping[str, Any]) -> Any:
    """A copy of the frozen dataclass ``obj`` with ``changes``, without running its checks again: for
    changes that keep them true (a device move, a dtype conversion, the same rows of every field)."""
    new = object.__new__(type(obj))
    for f in dataclasses.fields(obj):
        object.__setattr__(new, f.name, changes[f.name] if f.name in changes else getattr(obj, f.name))
    return new


@dataclass(frozen=True)
class BoundaryRefinement:
    """The kink cells of a batch's distance fields and their boundary segments (one type, checked once).

    Built per sample by `scgan_zoo.render.distance_field.drivable_field`, stored in the shards and collated
    by `scgan_zoo.data.stream.collate_drivable` (see `scgan_zoo.schema`); a batch carries it as
    ``DrivableRegions.refinement`` and the off-road metrics read it
    (`scgan_zoo.metrics.functional.fast_offroad_distance`).

    Args:
        kink_index: int [B, Hd, Wd]: at the top-left centre ``(row, col)`` of each kink cell, its row
            (>= 1) in ``kink_segments``; 0 elsewhere.
        kink_segments: int [B, 1 + N, C] rows of ``segments`` nearest to each kink cell's corners
            (row 0 is not used; C = 4 corners as written); with the rows before and after them (their
            ring neighbours, see `scgan_zoo.render.distance_field.DrivableField`) they are the cell's
            candidates.
        segments: float [B, S, 9] with the columns `scgan_zoo.schema.SEGMENT_COLUMNS`: oriented
            boundary segments from ``a`` to ``a + d`` (region on the left), ``1 / |d|^2`` and the vertex
            pseudo-normals at both ends, actor-frame metres.

    The shapes are checked when it is made (``ValueError`` naming the field); which rows the indices
    point at is checked per sample where shard data enters (`scgan_zoo.data.codec.decode_sample`).
    """

    kink_index: Tensor
    kink_segments: Tensor
    segments: Tensor

    def __post_init__(self) -> None:
        _check("drivable.kink_index", self.kink_index, (None, None, None))
        B = self.kink_index.shape[0]
        _check("drivable.kink_segments", self.kink_segments, (B, None, None))
        _check("drivable.segments", self.segments, (B, None, len(SEGMENT_COLUMNS)))
        if self.kink_segments.shape[1] < 2 or self.kink_segments.shape[2] < 1 or self.segments.shape[1] < 1:
            raise ValueError(
                "Batch.drivable: kink_segments needs >= 2 rows (row 0 unused) and >= 1 column, segments >= 1 row, "
                f"got {tuple(self.kink_segments.shape)} and {tuple(self.segments.shape)}"
            )

    def apply(self, fn: Any) -> BoundaryRefinement:
        """A copy with ``fn`` applied to every tensor; ``fn`` keeps shapes (not checked again)."""
        return _unchecked_copy(self, {f.name: fn(getattr(self, f.name)) for f in dataclasses.fields(self)})


@dataclass(frozen=True)
class DrivableRegions:
    """The actors' drivable regions, as the off-road metrics read them (actor frame, metres).

    Args:
        wkb: B shapely WKB polygons (``b""`` or an empty geometry = no region): the exact reference.
        dist: [B, Hd, Wd] signed distance to the region (< 0 inside, +inf for no region; float16 until
            `Batch.to_float`), on ``geometry``; None for a batch that carries polygons only.
        geometry: the field's `RasterGeometry`; None = `scgan_zoo.schema.default_drivable_field()`.
        refinement: the fields' kink cells and boundary segments (`BoundaryRefinement`, on ``dist``'s
            cells), or None.
    """

    wkb: list[Any]
    dist: Tensor | None = None
    geometry: RasterGeometry | None = None
    refinement: BoundaryRefinement | None = None

    def __post_init__(self) -> None:
        B = len(self.wkb)
        if self.dist is not None:
            _check("drivable.dist", self.dist, (B, None, None))
            if self.geometry is not None and tuple(self.dist.shape[1:]) != (self.geometry.height, self.geometry.width):
                raise ValueError(
                    f"Batch.drivable.dist is {tuple(self.dist.shape[1:])} cells but its geometry is {self.geometry}"
                )
        if self.refinement is not None:
            if self.dist is None:
                raise ValueError("Batch.drivable: kink_index, kink_segments and segments come together, with dist")
            _check("drivable.kink_index", self.refinement.kink_index, tuple(self.dist.shape))

    @property
    def refined(self) -> bool:
        """Whether the batch carries the kink cells and boundary segments."""
        return self.refinement is not None

    def apply(self, fn: Any) -> DrivableRegions:
        """A copy with ``fn`` applied to every tensor; ``fn`` keeps shapes (not checked again)."""
        return _unchecked_copy(self, {
            "dist": _move(self.dist, fn), "refinement": None if self.refinement is None else self.refinement.apply(fn),
        })

    def select(self, rows: list[int], fn: Any) -> DrivableRegions:
        """The regions of ``rows``, ``fn`` selecting the same rows of every tensor (not checked again)."""
        return _unchecked_copy(self.apply(fn), {"wkb": [self.wkb[i] for i in rows]})


@dataclass(frozen=True)
class Batch:
    """A batch of B samples; see the module docstring for the fields, their shapes and units.

    Frozen: a changed batch is a new one (``dataclasses.replace(batch, raster=...)``), checked again.
    The copies `to`, `pin_memory`, `to_float`, `apply` and slicing make are not checked again: they keep
    what was checked (shapes, the masks' dtype), so moving or slicing a batch costs no validation.
    """

    history: Tensor | None = None
    history_valid: Tensor | None = None
    future: Tensor | None = None
    future_valid: Tensor | None = None
    raster: Tensor | None = None
    neighbors: Tensor | None = None
    neighbors_valid: Tensor | None = None
    raster_geometry: RasterGeometry | None = None
    time_layout: TimeLayout | None = None
    drivable: DrivableRegions | None = None
    oracle_futures: Tensor | None = None
    oracle_weights: Tensor | None = None
    meta: list[dict[str, Any]] = field(default_factory=list)

    def __post_init__(self) -> None:
        if self.future is not None and self.future_valid is None:
            object.__setattr__(self, "future_valid", torch.ones(self.future.shape[:2], dtype=torch.bool, device=self.future.device))
        for name in ("history_valid", "future_valid", "neighbors_valid"):
            object.__setattr__(self, name, _as_bool(getattr(self, name)))
        B = self.size()
        if (self.history is None) != (self.history_valid is None):
            raise ValueError("Batch: history and history_valid come together")
        if self.history is not None:
            _check("history", self.history, (B, None, None))
            if self.history.shape[-1] < 2:
                raise ValueError(f"Batch.history must be [B, S, D >= 2], got {tuple(self.history.shape)}")
            _check("history_valid", self.history_valid, tuple(self.history.shape[:2]))
        lay = self.time_layout
        if lay is not None and self.history is not None and self.history.shape[1] != lay.history_steps:
            raise ValueError(f"Batch.history has {self.history.shape[1]} rows but time_layout is {lay}")
        if lay is not None and self.future is not None and self.future.shape[1] != lay.future_steps:
            raise ValueError(f"Batch.future has {self.future.shape[1]} points but time_layout is {lay}")
        if self.future is not None:
            _check("future", self.future, (B, None, 2))
            _check("future_valid", self.future_valid, tuple(self.future.shape[:2]))
        elif self.future_valid is not None:
            raise ValueError("Batch: future_valid without future")
        if self.raster is not None:
            _check("raster", self.raster, (B, None, None, None))
            g = self.raster_geometry
            if g is not None and tuple(self.raster.shape[2:]) != (g.height, g.width):
                raise ValueError(f"Batch.raster is {tuple(self.raster.shape[2:])} pixels but raster_geometry is {g}")
        if (self.neighbors is None) != (self.neighbors_valid is None):
            raise ValueError("Batch: neighbors and neighbors_valid come together")
        if self.neighbors is not None:
            _check("neighbors", self.neighbors, (B, None, None, None))
            _check("neighbors_valid", self.neighbors_valid, tuple(self.neighbors.shape[:3]))
            if self.history is not None and self.neighbors.shape[2:] != self.history.shape[1:]:
                raise ValueError(
                    f"Batch.neighbors must be [B, N, S, D] with history's S, D = {tuple(self.history.shape[1:])}, "
                    f"got {tuple(self.neighbors.shape)}"
                )
        self._check_oracle(B)
        if self.drivable is not None and len(self.drivable.wkb) != B:
            raise ValueError(f"Batch.drivable has {len(self.drivable.wkb)} regions for {B} samples")
        if self.meta and len(self.meta) != B:
            raise ValueError(f"Batch.meta has {len(self.meta)} entries for {B} samples")

    def _check_oracle(self, B: int) -> None:
        futures, weights = self.oracle_futures, self.oracle_weights
        if futures is None and weights is None:
            return
        if futures is None or weights is None:
            raise ValueError("Batch: oracle_futures and oracle_weights come together")
        T = self.future.shape[1] if self.future is not None else getattr(self.time_layout, "future_steps", None)
        _check("oracle_futures", futures, (B, None, T, 2))
        _check("oracle_weights", weights, tuple(futures.shape[:2]))
        for name, x in (("oracle_futures", futures), ("oracle_weights", weights)):
            if not x.is_floating_point():
                raise ValueError(f"Batch.{name} must be floating point, got {x.dtype}")
        if futures.device.type == "cpu" and not bool(torch.isfinite(futures).all()):
            raise ValueError("Batch.oracle_futures contains NaN or infinite values")
        if weights.device.type == "cpu" and not bool((torch.isfinite(weights) & (weights >= 0)).all()):
            raise ValueError("Batch.oracle_weights must be finite and >= 0 (0 = padding)")

    def __len__(self) -> int:
        """B, the number of samples."""
        return int(self.size())

    def size(self) -> int | torch.SymInt:
        """B as the tensors give it: a symbolic size while the batch is traced (`len` would fix it to the example's)."""
        for name in ("history", "future", "raster", "neighbors", "oracle_futures"):
            value = getattr(self, name)
            if value is not None:
                return value.shape[0]
        if self.drivable is not None:
            return len(self.drivable.wkb)
        return len(self.meta)

    def __getitem__(self, index: slice | Sequence[int] | Tensor) -> Batch:
        """The sub-batch of the samples ``index`` selects (a slice or 1-D indices), e.g. ``batch[2:4]``."""
        if isinstance(index, str):
            raise TypeError(f"Batch fields are attributes: batch.{index}, not batch[{index!r}]")
        if isinstance(index, int):
            raise TypeError("Batch[i]: index with a slice (batch[i : i + 1]) to keep the batch dimension")
        rows = list(range(len(self)))[index] if isinstance(index, slice) else torch.as_tensor(index).tolist()
        pick = torch.as_tensor(rows, dtype=torch.long)

        def select(t: Tensor) -> Tensor:
            return t[index] if isinstance(index, slice) else t.index_select(0, pick.to(t.device))

        changes = {f.name: _move(getattr(self, f.name), select) for f in dataclasses.fields(self)}
        changes["meta"] = [self.meta[i] for i in rows] if self.meta else []
        if self.drivable is not None:
            changes["drivable"] = self.drivable.select(rows, select)
        return _unchecked_copy(self, changes)

    def require(self, *names: str, by: str) -> Any:
        """The named fields (one value for one name); ``ValueError`` naming ``by`` if one is None."""
        values = [getattr(self, n) for n in names]
        missing = [n for n, v in zip(names, values, strict=True) if v is None]
        if missing:
            raise ValueError(f"{by} reads Batch.{', Batch.'.join(missing)}, which this batch does not have")
        return values[0] if len(values) == 1 else tuple(values)

    def window_index(self, by: str) -> Tensor:
        """``[B]`` int64: the index of each sample's ``meta["window"]`` among the batch's windows, numbered
        0, 1, ... in order of first appearance (the samples of one window share it). A window whose samples occur
        twice in the batch (the training stream's shuffle buffer mixes one pass over the data with the next) is two
        windows: the ``n``-th sample of an actor (``meta["actor_id"]``) of a window belongs to its ``n``-th copy.
        ``ValueError`` naming ``by`` when a sample has no window (only windowed data, e.g. ``data ethucy``, names
        them)."""
        missing = [i for i, m in enumerate(self.meta) if "window" not in m]
        if missing or not self.meta:
            raise ValueError(f'{by}: needs Batch.meta["window"] (windowed data such as `data ethucy`), which '
                             f"samples {missing[:5] or 'all'} lack")
        ids: dict[tuple[str, int], int] = {}
        seen: dict[tuple[str, str], int] = {}
        keys = []
        for m in self.meta:
            window, copy = str(m["window"]), 0
            if "actor_id" in m:
                copy = seen.get((window, str(m["actor_id"])), 0)
                seen[(window, str(m["actor_id"]))] = copy + 1
            keys.append(ids.setdefault((window, copy), len(ids)))
        device = next((t.device for t in (self.history, self.future) if t is not None), torch.device("cpu"))
        return torch.tensor(keys, dtype=torch.int64, device=device)

    def actor_frames(self, by: str) -> tuple[Tensor, Tensor]:
        """Each sample's actor frame in the world, from ``meta``: ``origin [B, 2]`` (m) and ``heading [B]`` (rad),
        so that ``p_world = origin + R(heading) p_actor``; ``ValueError`` naming ``by`` where ``meta`` lacks them."""
        missing = [i for i, m in enumerate(self.meta) if "origin_world" not in m or "heading_world" not in m]
        if missing or not self.meta:
            raise ValueError(f'{by}: needs Batch.meta["origin_world"] and ["heading_world"], which samples '
                             f"{missing[:5] or 'all'} lack")
        ref = next((t for t in (self.history, self.future) if t is not None), None)
        kw = {"device": ref.device, "dtype": ref.dtype} if ref is not None and ref.is_floating_point() else {}
        origin = torch.tensor([m["origin_world"] for m in self.meta], **kw)
        heading = torch.tensor([float(m["heading_world"]) for m in self.meta], **kw)
        return origin, heading

    def scene_raster(self, by: str) -> Tensor:
        """``raster`` as float in [0, 1] (`raster_to_float`), whether the batch came from the loader (uint8) or
        went through `to_float`; ``ValueError`` naming ``by`` without a raster. Every model reads it so."""
        return raster_to_float(self.require("raster", by=by))

    @property
    def device(self) -> torch.device:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, Tensor):
                return value.device
        return torch.device("cpu")

    def apply(self, fn: Any) -> Batch:
        """A copy with ``fn`` applied to every tensor (the drivable data's included). ``fn`` must keep each
        tensor's shape and the masks bool (a device move, a copy, a float dtype): the copy is not checked again."""
        changes = {f.name: _move(getattr(self, f.name), fn) for f in dataclasses.fields(self)}
        if self.drivable is not None:
            changes["drivable"] = self.drivable.apply(fn)
        return _unchecked_copy(self, changes)

    def to(self, device: torch.device | str, non_blocking: bool = False) -> Batch:
        """A copy on ``device`` (what Lightning calls to move a batch)."""
        return self.apply(lambda t: t.to(device, non_blocking=non_blocking))

    def pin_memory(self) -> Batch:
        return self.apply(lambda t: t.pin_memory())

    def to_float(self) -> Batch:
        """uint8 raster -> float32 in [0, 1]; float16 distance field -> float32 (no copy when already so)."""
        changes: dict[str, Any] = {}
        if self.raster is not None and self.raster.dtype == torch.uint8:
            changes["raster"] = raster_to_float(self.raster)
        d = self.drivable
        if d is not None and d.dist is not None and d.dist.dtype != torch.float32:
            changes["drivable"] = _unchecked_copy(d, {"dist": d.dist.float()})
        return _unchecked_copy(self, changes) if changes else self

    def to_dict(self) -> dict[str, Any]:
        """The collated schema keys (the inverse of `from_dict`; None fields are left out)."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
               if f.name not in ("drivable", "raster_geometry", "time_layout") and getattr(self, f.name) is not None}
        if self.drivable is not None:
            d, r = self.drivable, self.drivable.refinement
            parts = (d.wkb, d.dist) + ((r.kink_index, r.kink_segments, r.segments) if r is not None else (None,) * 3)
            out.update({k: v for k, v in zip(REGION_KEYS, parts, strict=True) if v is not None})
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Batch:
        """A batch from the collated schema keys (`scgan_zoo.schema`): tensors, ``drivable`` (a list of
        WKB), the ``drivable_*`` arrays and ``meta``; the geometries are read from ``meta``."""
        fields = {f.name for f in dataclasses.fields(cls)} - {"drivable", "raster_geometry", "time_layout"}
        unknown = sorted(set(data) - fields - set(REGION_KEYS))
        if unknown:
            raise KeyError(f"Batch.from_dict: unknown keys {unknown} (known: {sorted(fields | set(REGION_KEYS))})")
        meta = list(data.get("meta") or [])
        kwargs: dict[str, Any] = {k: data[k] for k in fields if k in data}
        kwargs["meta"] = meta
        kwargs["raster_geometry"] = shared_meta_value(meta, "raster_geometry")
        kwargs["time_layout"] = shared_meta_value(meta, "time_layout", TimeLayout.from_dict)
        if any(k in data for k in REGION_KEYS):
            if "drivable" not in data:
                raise KeyError("Batch.from_dict: drivable_* arrays without the drivable polygons (key 'drivable')")
            parts = [data.get(k) for k in REFINEMENT_KEYS]
            if any(p is not None for p in parts) and any(p is None for p in parts):
                raise ValueError("Batch.drivable: kink_index, kink_segments and segments come together, with dist")
            kwargs["drivable"] = DrivableRegions(
                wkb=list(data["drivable"]),
                dist=data.get("drivable_dist"),
                geometry=shared_meta_value(meta, "drivable_dist_geometry"),
                refinement=BoundaryRefinement(*parts) if parts[0] is not None else None,
            )
        return cls(**kwargs)
