"""Metrics per scene of the data (``Batch.meta["scene_id"]``), kept as summable states so that a column's value
on any subset of the scenes (a bootstrap resample over test scenes, say) can be recomputed from the record.

`ByScene(metrics)` takes a collection fed ``update(preds, batch)`` whose members keep their value as a ratio of
summable states (``sum_count()``: every member of `paper_metrics()` and `oracle_metrics()`) and routes each
scene's actors of a batch to it; ``compute()`` gives, per scene::

    {scene_id: {"actors": n, "sums": {column: s}, "counts": {column: c}}}

with ``s / c`` the column's value on that scene, and `pooled_value` the value on a set of scenes
(``sum s / sum c``: the whole split's value when every scene is taken, the same number the collection gives).
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import torch
from torch import Tensor
from torchmetrics import Metric, MetricCollection
from torchmetrics.utilities import dim_zero_cat

from scgan_zoo.batch import Batch

SceneRecord = Mapping[str, Any]
"""One scene's entry of `ByScene.compute`: ``{"actors": n, "sums": {column: s}, "counts": {column: c}}``."""


def _scene_key(scene: str) -> int:
    """An int64 key of a scene name, the same in every process (states must be tensors to be gathered)."""
    return int.from_bytes(hashlib.blake2b(scene.encode(), digest_size=8).digest(), "little", signed=True)


class ByScene(Metric):
    """``metrics`` per scene: ``update(preds [B, K, T, 2], batch)`` groups the batch's actors by
    ``Batch.meta["scene_id"]`` and records each group's ``sum_count()`` of every member (so an actor is
    counted exactly as the collection counts it); ``compute()`` sums them per scene (module docstring).

    Args:
        metrics: a `MetricCollection` fed ``update(preds, batch)`` whose members have ``sum_count()``
            (a TypeError names one that has not).
        requires: `Batch` fields a batch must carry to be counted (e.g. ``("oracle_futures",)`` for
            `oracle_metrics()`); a batch without one is skipped, as the task skips the oracle's metrics there.

    The groups are ``cat`` states (a scene split across batches or DDP ranks is still one scene). A scene's
    name comes from the process that saw it; on a rank that did not, ``compute`` names it by its key
    (``"scene-<16 hex digits>"``).
    """

    full_state_update = False
    is_differentiable = False

    keys: list[Tensor]
    actors: list[Tensor]
    sums: list[Tensor]
    counts: list[Tensor]

    def __init__(self, metrics: MetricCollection, requires: Sequence[str] = (), **kwargs: Any) -> None:
        super().__init__(**kwargs)
        if not isinstance(metrics, MetricCollection):
            raise TypeError(f"ByScene needs a MetricCollection, got {type(metrics).__name__}")
        self.scratch = metrics.clone()
        self.columns = list(self.scratch.keys(keep_base=True))
        for name, member in self.scratch.items(keep_base=True):
            try:
                member.sum_count()
            except AttributeError as e:
                raise TypeError(f"ByScene: metric {name!r} keeps no (sum, count) states ({e})") from None
        unknown = [f for f in requires if f not in Batch.__dataclass_fields__]
        if unknown:
            raise ValueError(f"ByScene(requires=...): {unknown} are not Batch fields")
        self.requires = tuple(requires)
        self._names: dict[int, str] = {}
        for state in ("keys", "actors", "sums", "counts"):
            self.add_state(state, default=[], dist_reduce_fx="cat")

    def update(self, preds: Tensor, batch: Batch) -> None:
        if any(getattr(batch, f) is None for f in self.requires):
            return
        if not batch.meta or any("scene_id" not in m for m in batch.meta):
            raise ValueError('ByScene groups by Batch.meta["scene_id"], which samples of this batch lack')
        groups: dict[str, list[int]] = {}
        for i, m in enumerate(batch.meta):
            groups.setdefault(str(m["scene_id"]), []).append(i)
        members = [m for _, m in self.scratch.items(keep_base=True)]
        for scene, rows in groups.items():
            idx = torch.tensor(rows, dtype=torch.long)
            self.scratch.reset()
            self.scratch.update(preds[idx.to(preds.device)], batch[idx])
            terms = [m.sum_count() for m in members]
            self.sums.append(torch.stack([s.double().to(self.device) for s, _ in terms])[None])
            self.counts.append(torch.stack([c.double().to(self.device) for _, c in terms])[None])
            key = _scene_key(scene)
            self._names[key] = scene
            self.keys.append(torch.tensor([key], dtype=torch.int64, device=self.device))
            self.actors.append(torch.tensor([len(rows)], dtype=torch.int64, device=self.device))

    def compute(self) -> dict[str, dict[str, Any]]:
        if isinstance(self.keys, list) and not self.keys:  # (after a DDP sync the states are tensors)
            return {}
        keys, actors = dim_zero_cat(self.keys), dim_zero_cat(self.actors)
        sums, counts = dim_zero_cat(self.sums), dim_zero_cat(self.counts)
        out: dict[str, dict[str, Any]] = {}
        for key in torch.unique(keys).tolist():
            rows = keys == key
            s, c = sums[rows].sum(0).tolist(), counts[rows].sum(0).tolist()
            name = self._names.get(key, f"scene-{key & (2**64 - 1):016x}")
            out[name] = {"actors": int(actors[rows].sum()), "sums": dict(zip(self.columns, s, strict=True)),
                         "counts": dict(zip(self.columns, c, strict=True))}
        return dict(sorted(out.items()))

    def reset(self) -> None:
        self.scratch.reset()
        super().reset()


def pooled_value(per_scene: Mapping[str, SceneRecord], column: str, scenes: Iterable[str] | None = None) -> float:
    """``column``'s value on ``scenes`` (default: all) of a `ByScene.compute` result: the sum of their sums over
    the sum of their counts (a scene listed twice counts twice); NaN when nothing was counted. KeyError naming
    a scene or column that is not there.

    >>> per_scene = {"a": {"actors": 2, "sums": {"l2": 3.0}, "counts": {"l2": 2}},
    ...              "b": {"actors": 1, "sums": {"l2": 5.0}, "counts": {"l2": 1}}}
    >>> pooled_value(per_scene, "l2"), pooled_value(per_scene, "l2", ["b", "b", "a"])
    (2.6666666666666665, 3.25)
    """
    total = count = 0.0
    for scene in per_scene if scenes is None else scenes:
        if scene not in per_scene:
            raise KeyError(f"scene {scene!r} is not in the per-scene record")
        rec = per_scene[scene]
        if column not in rec["sums"]:
            raise KeyError(f"column {column!r} is not in scene {scene!r}'s record (it has {sorted(rec['sums'])})")
        total += rec["sums"][column]
        count += rec["counts"][column]
    return total / count if count else math.nan
