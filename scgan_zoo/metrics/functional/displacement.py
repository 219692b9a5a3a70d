"""Displacement errors: ADE / FDE, mean@K and min@K, and the samples' spread.

>>> preds = torch.tensor([[[[1.0, 0.0], [2.0, 0.0]], [[0.0, 3.0], [0.0, 4.0]]]])  # [B=1, K=2, T=2, 2]
>>> target = torch.zeros(1, 2, 2)
>>> float(displacement_error(preds, target, point="avg", over_samples="min"))  # sample 0: (1 + 2) / 2
1.5
>>> float(displacement_error(preds, target, point="final", over_samples="mean"))  # (2 + 4) / 2
3.0
"""

from __future__ import annotations

import torch
from torch import Tensor

from scgan_zoo.metrics.functional._common import (
    OverSamples,
    Point,
    _check_choice,
    _check_trajectories,
    _mean_compute,
    _point_mask,
)


def displacement_errors(preds: Tensor, target: Tensor) -> Tensor:
    """L2 distances [B, K, T] between each predicted point and the ground truth at that time."""
    return torch.linalg.vector_norm(preds - target[:, None], dim=-1)


def _displacement_update(
    preds: Tensor,
    target: Tensor,
    valid: Tensor | None = None,
    point: Point = "avg",
    over_samples: OverSamples = "mean",
) -> tuple[Tensor, Tensor]:
    """Sum over actors of the per-actor displacement error, and the number of actors counted.

    Per actor and sample: mean L2 error over the evaluated timesteps (ADE) or the final-point
    error (FDE); then mean or min over the K samples. Actors without an evaluated point are skipped.
    Returns ``(sum [] float64, count [] int64)``.
    """
    _check_choice("point", point, ("avg", "final"))
    _check_choice("over_samples", over_samples, ("mean", "min"))
    mask = _point_mask(_check_trajectories(preds, target, valid), point)  # [B, T]
    err = displacement_errors(preds.double(), target.double())  # [B, K, T]
    n = mask.sum(-1)  # [B]
    # where(), not a product: unobserved ground truth may hold NaN
    per_sample = torch.where(mask[:, None], err, 0.0).sum(-1) / n.clamp(min=1)[:, None]  # [B, K]
    per_actor = per_sample.mean(-1) if over_samples == "mean" else per_sample.amin(-1)
    counted = n > 0
    return per_actor[counted].sum(), counted.sum()


def _displacement_compute(total: Tensor, count: Tensor) -> Tensor:
    return _mean_compute(total, count)


def displacement_error(
    preds: Tensor,
    target: Tensor,
    valid: Tensor | None = None,
    point: Point = "avg",
    over_samples: OverSamples = "mean",
) -> Tensor:
    """ADE (``point="avg"``) or FDE (``"final"``) over a batch, mean@K or min@K (see `DisplacementError`)."""
    return _displacement_compute(*_displacement_update(preds, target, valid, point, over_samples))
