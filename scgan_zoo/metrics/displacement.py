"""Displacement errors (ADE / FDE, mean@K and min@K) as a torchmetrics `Metric`."""

from __future__ import annotations

import hashlib
from typing import Any

import torch
from torch import Tensor
from torchmetrics import Metric
from torchmetrics.utilities import dim_zero_cat

from scgan_zoo.batch import Batch
from scgan_zoo.metrics.base import SumCountMetric
from scgan_zoo.metrics.functional._common import OverSamples, Point, _check_choice, _mean_compute
from scgan_zoo.metrics.functional.displacement import (
    _displacement_update,
    per_sample_errors,
    window_min_displacement_error,
    z_sensitivity,
)


class DisplacementError(SumCountMetric):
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

    def __init__(self, point: Point = "avg", over_samples: OverSamples = "mean", **kwargs: Any) -> None:
        super().__init__(**kwargs)
        _check_choice("point", point, ("avg", "final"))
        _check_choice("over_samples", over_samples, ("mean", "min"))
        self.point = point
        self.over_samples = over_samples

    def update(self, preds: Tensor, target: Tensor, valid: Tensor | None = None) -> None:
        self.accumulate(*_displacement_update(preds, target, valid, self.point, self.over_samples))

    def batch_inputs(self, batch: Batch) -> tuple[tuple[Any, ...], dict[str, Any]]:
        """The ``update`` arguments after ``preds`` taken from a `Batch`: ``(args, kwargs)``."""
        return batch.require("future", "future_valid", by=type(self).__name__), {}

    def update_from_batch(self, preds: Tensor, batch: Batch) -> None:
        """``update(preds, batch.future, batch.future_valid)``."""
        args, kwargs = self.batch_inputs(batch)
        self.update(preds, *args, **kwargs)


def window_ids(metas: list[dict[str, Any]]) -> Tensor:
    """``[B]`` int64 ids of the samples' ``meta["window"]`` names, the same in every process (a hash)."""
    missing = [i for i, m in enumerate(metas) if "window" not in m]
    if missing or not metas:
        raise ValueError(
            "the Social-GAN convention groups by Batch.meta['window'], which these samples do not have (it is "
            "written by `data ethucy`); use DisplacementError for per-actor best-of-K"
        )
    digest = (hashlib.blake2b(str(m["window"]).encode(), digest_size=8).digest() for m in metas)
    return torch.tensor([int.from_bytes(d, "little", signed=True) for d in digest], dtype=torch.int64)


class WindowMinDisplacementError(Metric):
    """ADE / FDE best of K in the convention of the Social-GAN code (ETH/UCY benchmarks): per window, the sample
    with the lowest error summed over the window's pedestrians; averaged over pedestrians.

    ``update(preds [B, K, T, 2], target [B, T, 2], windows [B] int, valid [B, T] | None)``; `batch_inputs`
    reads the windows from ``Batch.meta["window"]``. The per-actor errors are kept (``cat`` states) and
    grouped in ``compute``, so a window split across batches or DDP ranks is still scored as one.

    Args:
        point: ``"avg"`` (ADE) or ``"final"`` (FDE).
    """

    is_differentiable = False
    higher_is_better = False
    full_state_update = False

    errors: list[Tensor]
    windows: list[Tensor]

    def __init__(self, point: Point = "avg", **kwargs: Any) -> None:
        super().__init__(**kwargs)
        _check_choice("point", point, ("avg", "final"))
        self.point = point
        self.add_state("errors", default=[], dist_reduce_fx="cat")
        self.add_state("windows", default=[], dist_reduce_fx="cat")

    def update(self, preds: Tensor, target: Tensor, windows: Tensor, valid: Tensor | None = None) -> None:
        errors, counted = per_sample_errors(preds, target, valid, self.point)
        if windows.shape != (preds.shape[0],):
            raise ValueError(f"windows must be [B] = [{preds.shape[0]}], got {tuple(windows.shape)}")
        self.errors.append(errors[counted])
        self.windows.append(windows.to(errors.device)[counted])

    def compute(self) -> Tensor:
        errors = dim_zero_cat(self.errors) if self.errors else torch.zeros(0, 1, dtype=torch.float64)
        windows = dim_zero_cat(self.windows) if self.windows else torch.zeros(0, dtype=torch.int64)
        return _mean_compute(*window_min_displacement_error(errors, windows))

    def batch_inputs(self, batch: Batch) -> tuple[tuple[Any, ...], dict[str, Any]]:
        future, valid = batch.require("future", "future_valid", by=type(self).__name__)
        return (future, window_ids(batch.meta), valid), {}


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


class SampleSpread(SumCountMetric):
    """Diversity of the samples: the mean over actors of `sample_spread` (metres, the 4 s points).

    A mode-collapsed generator scores ~0; it does not need the ground truth.
    ``update(preds [B, K, T, 2])``; `batch_inputs` takes nothing from the batch.
    """

    is_differentiable = True
    higher_is_better = True

    def update(self, preds: Tensor) -> None:
        spread = sample_spread(preds)
        self.accumulate(spread.sum(), spread.numel())

    def batch_inputs(self, batch: Batch) -> tuple[tuple[Any, ...], dict[str, Any]]:
        return (), {}


class ZSensitivity(SumCountMetric):
    """The generator's sensitivity to z: the mean over actors of `z_sensitivity` (mean pairwise sample distance
    over mean pairwise noise distance; metres per unit of noise distance). A generator that ignores its noise
    (mode collapse in the sense of MSGAN, Mao et al. 2019) scores ~0; actors whose noises are all equal are left
    out.

    ``update(preds [B, K, T, 2], noise [B, K, Z])``: the samples and the noise they were generated from (not
    a `paper_metrics` member: it needs the noise, which the batch does not hold).
    """

    is_differentiable = True
    higher_is_better = True

    def update(self, preds: Tensor, noise: Tensor) -> None:
        ratio = z_sensitivity(preds, noise)
        known = ~torch.isnan(ratio)
        self.accumulate(ratio[known].sum(), int(known.sum()))
