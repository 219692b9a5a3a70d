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
    _check_choice("over_samples", over_samples, ("mean", "min"))
    per_sample, counted = per_sample_errors(preds, target, valid, point)  # [B, K], [B]
    per_actor = per_sample.mean(-1) if over_samples == "mean" else per_sample.amin(-1)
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


def per_sample_errors(preds: Tensor, target: Tensor, valid: Tensor | None = None, point: Point = "avg") -> tuple[Tensor, Tensor]:
    """Each sample's ADE (``"avg"``) or FDE (``"final"``) per actor ``[B, K]`` (float64) and whether the
    actor has an evaluated point ``[B]``."""
    _check_choice("point", point, ("avg", "final"))
    mask = _point_mask(_check_trajectories(preds, target, valid), point)
    err = displacement_errors(preds.double(), target.double())
    n = mask.sum(-1)
    # where(), not a product: unobserved ground truth may hold NaN
    return torch.where(mask[:, None], err, 0.0).sum(-1) / n.clamp(min=1)[:, None], n > 0


def window_min_displacement_error(
    errors: Tensor, windows: Tensor
) -> tuple[Tensor, Tensor]:
    """Social-GAN's best of K: per window, the sample whose error *summed over the window's actors* is lowest.

    ``errors [N, K]`` per actor and sample (`per_sample_errors`), ``windows [N]`` int ids (the actors of one
    window share one). Returns ``(sum over windows of that lowest sum [], number of actors [])``; their
    ratio is the benchmark's ADE/FDE. Unlike the per-actor minimum, all actors of a window must use the
    same sample.

    >>> errors = torch.tensor([[1.0, 3.0], [3.0, 1.0]], dtype=torch.float64)  # 2 actors of one window, K = 2
    >>> total, count = window_min_displacement_error(errors, torch.tensor([7, 7]))
    >>> float(total / count)  # both samples sum to 4: (1 + 3) / 2; the per-actor minimum would give 1
    2.0
    >>> total, count = window_min_displacement_error(errors, torch.tensor([7, 8]))  # one actor each
    >>> float(total / count)
    1.0
    """
    if errors.ndim != 2 or windows.shape != errors.shape[:1]:
        raise ValueError(f"errors must be [N, K] and windows [N], got {tuple(errors.shape)} and {tuple(windows.shape)}")
    if not len(windows):
        return errors.new_zeros(()), torch.zeros((), dtype=torch.int64, device=errors.device)
    _, group = torch.unique(windows, return_inverse=True)
    sums = errors.new_zeros(int(group.max()) + 1, errors.shape[1]).index_add_(0, group, errors)  # [W, K]
    return sums.amin(dim=1).sum(), torch.tensor(len(windows), dtype=torch.int64, device=errors.device)
