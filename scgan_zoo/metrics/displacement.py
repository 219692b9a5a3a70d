"""Displacement errors (ADE / FDE, mean@K and min@K) as a torchmetrics `Metric`."""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor
from torchmetrics import Metric

from scgan_zoo.batch import Batch
from scgan_zoo.metrics.functional._common import OverSamples, Point, _check_choice
from scgan_zoo.metrics.functional.displacement import _displacement_compute, _displacement_update


class DisplacementError(Metric):
    """Average (ADE) or final (FDE) displacement error in metres, over K samples per actor.

    Per actor and sample, ADE is the mean L2 error over the valid future timesteps and FDE the L2
    error at the final point ``T - 1`` (4 s); actors whose final ground-truth point is invalid are
    left out of FDE. Over the K samples the per-sample errors are averaged (``"mean"``, mean@K) or
    minimised (``"min"``, min@K). min-FDE is the minimum over samples of the final-point error, so
    it may come from a different sample than the one attaining min-ADE. The dataset value is the
    mean over counted actors, kept as a (sum, count) state pair so it is exact under DDP.

    Args:
        point: ``"avg"`` (ADE) or ``"final"`` (FDE).
        over_samples: ``"mean"`` or ``"min"`` over the K samples.

    ``update(preds [B, K, T, 2], target [B, T, 2], valid [B, T] | None)``; `update_from_batch` and
    `batch_inputs` take a datamodule batch (``future``, ``future_valid``). ``compute()`` is NaN
    before any actor was counted.
    """

    is_differentiable = True
    higher_is_better = False
    full_state_update = False

    total: Tensor
    count: Tensor

    def __init__(self, point: Point = "avg", over_samples: OverSamples = "mean", **kwargs: Any) -> None:
        super().__init__(**kwargs)
        _check_choice("point", point, ("avg", "final"))
        _check_choice("over_samples", over_samples, ("mean", "min"))
        self.point = point
        self.over_samples = over_samples
        self.add_state("total", default=torch.tensor(0.0, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("count", default=torch.tensor(0, dtype=torch.int64), dist_reduce_fx="sum")

    def update(self, preds: Tensor, target: Tensor, valid: Tensor | None = None) -> None:
        total, count = _displacement_update(preds, target, valid, self.point, self.over_samples)
        self.total += total.to(self.total)
        self.count += count.to(self.count)

    def compute(self) -> Tensor:
        return _displacement_compute(self.total, self.count)

    def batch_inputs(self, batch: Batch) -> tuple[tuple[Any, ...], dict[str, Any]]:
        """The ``update`` arguments after ``preds`` taken from a `Batch`: ``(args, kwargs)``."""
        return batch.require("future", "future_valid", by=type(self).__name__), {}

    def update_from_batch(self, preds: Tensor, batch: Batch) -> None:
        """``update(preds, batch.future, batch.future_valid)``."""
        args, kwargs = self.batch_inputs(batch)
        self.update(preds, *args, **kwargs)


def sample_spread(preds: Tensor) -> Tensor:
    """Per-actor spread of the final points: mean distance of the K samples' last points to their mean.

    ``preds [B, K, T, 2]`` -> ``[B]`` (metres). 0 for collapsed (identical) samples.

    >>> preds = torch.zeros(1, 2, 8, 2)
    >>> preds[0, 1, -1] = torch.tensor([2.0, 0.0])
    >>> sample_spread(preds)
    tensor([1.])
    """
    if preds.ndim != 4 or preds.shape[-1] != 2:
        raise ValueError(f"preds must be [B, K, T, 2], got {tuple(preds.shape)}")
    final = preds[:, :, -1]
    return torch.linalg.vector_norm(final - final.mean(dim=1, keepdim=True), dim=-1).mean(dim=1)


class SampleSpread(Metric):
    """Diversity of the samples: the mean over actors of `sample_spread` (metres, the 4 s points).

    A mode-collapsed generator scores ~0; it does not need the ground truth.
    ``update(preds [B, K, T, 2])``; `batch_inputs` takes nothing from the batch.
    """

    is_differentiable = True
    higher_is_better = True
    full_state_update = False

    total: Tensor
    count: Tensor

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.add_state("total", default=torch.tensor(0.0, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("count", default=torch.tensor(0, dtype=torch.int64), dist_reduce_fx="sum")

    def update(self, preds: Tensor) -> None:
        spread = sample_spread(preds)
        self.total += spread.sum().to(self.total)
        self.count += spread.numel()

    def compute(self) -> Tensor:
        return _displacement_compute(self.total, self.count)

    def batch_inputs(self, batch: Batch) -> tuple[tuple[Any, ...], dict[str, Any]]:
        return (), {}
