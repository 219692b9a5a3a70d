"""`SumCountMetric`: a mean over actors kept as a (sum, count) state pair, so the value is exact under DDP."""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor
from torchmetrics import Metric

from scgan_zoo.metrics.functional._common import _mean_compute


class SumCountMetric(Metric):
    """States ``total`` (float64) and ``count`` (int64), summed across processes; ``compute()`` is their
    ratio (NaN before anything was counted). Subclasses add each batch's statistics with `accumulate`."""

    full_state_update = False

    total: Tensor
    count: Tensor

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.add_state("total", default=torch.tensor(0.0, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("count", default=torch.tensor(0, dtype=torch.int64), dist_reduce_fx="sum")

    def accumulate(self, total: Tensor, count: Tensor | int) -> None:
        self.total += total.to(self.total)
        self.count += torch.as_tensor(count).to(self.count)

    def compute(self) -> Tensor:
        return _mean_compute(self.total, self.count)

    def sum_count(self) -> tuple[Tensor, Tensor]:
        """The value as a ratio of summable states, ``compute() == sum / count``: ``(total, count)``. Summing
        them over parts of a dataset (scenes, say) and dividing gives the value on those parts."""
        return self.total, self.count
