"""Metrics per manoeuvre class of the ground truth (`functional.manoeuvres`): SC-GAN's claim is about turns.

`ByManoeuvre(metrics)` keeps one clone of a metric collection fed ``update(preds, batch)`` (e.g.
`paper_metrics()` or `leaderboard_from_samples()`) per class and routes each actor to its class's clone;
``compute()`` gives ``{class: {metric: value, "actors": n}}`` for the classes that occurred.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor, nn
from torchmetrics import Metric, MetricCollection

from scgan_zoo.batch import Batch
from scgan_zoo.metrics.functional.manoeuvres import MANOEUVRES, classify_manoeuvres
from scgan_zoo.schema import PAPER_LAYOUT


class ByManoeuvre(Metric):
    """``metrics`` per manoeuvre class; ``update(preds [B, K, T, 2], batch)`` (reads ``history``, ``future``,
    ``future_valid`` and the batch's time layout for the future spacing). Unclassified actors (fewer than two
    valid future points) are left out."""

    full_state_update = False
    counts: Tensor

    def __init__(self, metrics: MetricCollection, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.per_class = nn.ModuleDict({name: metrics.clone() for name in MANOEUVRES})
        self.add_state("counts", default=torch.zeros(len(MANOEUVRES), dtype=torch.int64), dist_reduce_fx="sum")

    def update(self, preds: Tensor, batch: Batch) -> None:
        history, future, valid = batch.require("history", "future", "future_valid", by=type(self).__name__)
        dt = (batch.time_layout or PAPER_LAYOUT).future_dt
        classes = classify_manoeuvres(history, future, valid, dt)
        for i, name in enumerate(MANOEUVRES):
            idx = (classes == i).nonzero()[:, 0]
            if idx.numel():
                self.per_class[name].update(preds[idx], batch[idx.cpu()])
                self.counts[i] += idx.numel()

    def compute(self) -> dict[str, dict[str, float]]:
        out = {}
        for i, name in enumerate(MANOEUVRES):
            if int(self.counts[i]) > 0:
                values = self.per_class[name].compute()
                out[name] = {**{k: float(v) for k, v in values.items()}, "actors": int(self.counts[i])}
        return out

    def reset(self) -> None:
        for m in self.per_class.values():
            m.reset()
        super().reset()
