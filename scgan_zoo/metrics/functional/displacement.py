"""Displacement errors: ADE / FDE, mean@K and min@K, and the samples' spread; the generator's sensitivity to its
noise (`z_sensitivity`, a mode-collapse diagnostic).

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


def pairwise_sample_distances(samples: Tensor, noise: Tensor) -> tuple[Tensor, Tensor]:
    """The distances between every two samples of an actor and between their noises.

    For samples ``i < j`` of an actor: ``d_x = mean_t ||x_i,t - x_j,t||_2`` (metres, the mean over the T points)
    and ``d_z = ||z_i - z_j||_2`` (the noise vectors' Euclidean distance).

    Args:
        samples: ``[B, K, T, 2]`` generated trajectories, K >= 2.
        noise: ``[B, K, Z]`` the noise each sample was generated from.

    Returns ``(d_x, d_z)``, each ``[B, K (K - 1) / 2]``, pairs in the order of ``torch.triu_indices(K, K, 1)``.

    >>> samples = torch.zeros(1, 2, 3, 2)
    >>> samples[0, 1, 0] = torch.tensor([3.0, 0.0])  # one point 3 m off, the other two equal
    >>> d_x, d_z = pairwise_sample_distances(samples, torch.tensor([[[0.0, 0.0], [3.0, 4.0]]]))
    >>> d_x, d_z
    (tensor([[1.]]), tensor([[5.]]))
    """
    if samples.ndim != 4 or samples.shape[-1] != 2 or samples.shape[1] < 2:
        raise ValueError(f"samples must be [B, K >= 2, T, 2], got {tuple(samples.shape)}")
    if noise.ndim != 3 or noise.shape[:2] != samples.shape[:2]:
        raise ValueError(f"noise must be [B, K={samples.shape[1]}, Z] matching samples, got {tuple(noise.shape)}")
    i, j = torch.triu_indices(samples.shape[1], samples.shape[1], 1, device=samples.device)
    d_x = torch.linalg.vector_norm(samples[:, i] - samples[:, j], dim=-1).mean(dim=-1)
    d_z = torch.linalg.vector_norm(noise[:, i] - noise[:, j], dim=-1).to(d_x.dtype)
    return d_x, d_z


def z_sensitivity(samples: Tensor, noise: Tensor) -> Tensor:
    """Per actor, the generator's sensitivity to its noise: the mean pairwise distance of the samples divided by
    the mean pairwise distance of their noises (`pairwise_sample_distances`; metres per unit of noise distance).

    ``samples [B, K, T, 2]``, ``noise [B, K, Z]`` -> ``[B]``; 0 for a generator that ignores z (collapsed), NaN for
    an actor whose noises are all equal.

    >>> samples = torch.zeros(1, 2, 8, 2)
    >>> samples[0, 1] = torch.tensor([3.0, 4.0])  # every point 5 m from sample 0's
    >>> noise = torch.tensor([[[0.0, 0.0], [2.0, 0.0]]])  # the noises 2 apart
    >>> z_sensitivity(samples, noise)
    tensor([2.5000])
    """
    d_x, d_z = pairwise_sample_distances(samples, noise)
    d_z = d_z.mean(dim=1)
    return torch.where(d_z > 0, d_x.mean(dim=1) / d_z.clamp_min(torch.finfo(d_z.dtype).tiny), torch.nan)
