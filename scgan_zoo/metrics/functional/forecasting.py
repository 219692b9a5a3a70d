"""The motion-forecasting leaderboards' metrics over K weighted modes (Argoverse 2 convention).

Per actor, the modes are the ``k`` most probable ones (their probabilities renormalized to sum to 1);
the *selected* mode is the one with the lowest final displacement error, and every metric reads that
one mode: minFDE_k is its final error, minADE_k its average error (not an independent minimum over the
modes), a miss is minFDE_k > ``miss_threshold`` (2 m), brier-minFDE_k is minFDE_k + (1 - p)^2 with p
its probability. K = 1 is the most probable mode.

>>> modes = torch.tensor([[[[0.0, 0.0], [2.5, 0.0]], [[2.0, 0.0], [1.0, 0.0]]]])  # [B=1, M=2, T=2, 2]
>>> probs = torch.tensor([[0.75, 0.25]])
>>> target = torch.zeros(1, 2, 2)
>>> {k: round(float(v), 4) for k, v in forecasting_metrics(modes, probs, target, k=2).items()}
{'min_ade': 1.5, 'min_fde': 1.0, 'miss_rate': 0.0, 'brier_min_fde': 1.5625}

Mode 1 ends 1 m from the truth (mode 0: 2.5 m), so it is selected, and minADE is its ADE, 1.5 m, although
mode 0's is lower (1.25 m); its probability 0.25 adds (1 - 0.25)^2 = 0.5625.
"""

from __future__ import annotations

import torch
from torch import Tensor

from scgan_zoo.metrics.functional._common import _check_trajectories, _mean_compute
from scgan_zoo.metrics.functional.displacement import per_sample_errors

FORECASTING_KEYS = ("min_ade", "min_fde", "miss_rate", "brier_min_fde")
MISS_THRESHOLD = 2.0  # m, Argoverse's miss threshold at the final point


def top_k_modes(modes: Tensor, probs: Tensor, k: int) -> tuple[Tensor, Tensor]:
    """The ``k`` most probable modes ``[B, k, T, 2]`` and their probabilities renormalized to sum to 1 ``[B, k]``."""
    if probs.shape != modes.shape[:2]:
        raise ValueError(f"probs must be [B, M] = {tuple(modes.shape[:2])} to match modes, got {tuple(probs.shape)}")
    if k < 1 or k > modes.shape[1]:
        raise ValueError(f"k must be in [1, {modes.shape[1]}] (the number of modes), got {k}")
    if not bool(torch.isfinite(probs).all()) or bool((probs < 0).any()):
        raise ValueError("probs must be finite and non-negative")
    # a stable sort, so that ties take the earlier mode (`Tensor.topk` picks any of them)
    idx = probs.argsort(dim=1, descending=True, stable=True)[:, :k]
    p = probs.gather(1, idx)
    chosen = modes.gather(1, idx[:, :, None, None].expand(-1, -1, *modes.shape[2:]))
    total = p.sum(1, keepdim=True)
    p = torch.where(total > 0, p / total.clamp_min(1e-30), torch.full_like(p, 1.0 / k))
    return chosen, p


def _forecasting_update(
    modes: Tensor, probs: Tensor, target: Tensor, valid: Tensor | None = None, k: int = 6,
    miss_threshold: float = MISS_THRESHOLD,
) -> tuple[dict[str, Tensor], Tensor]:
    """Sums over the actors of each metric ``{key: [] float64}`` and the number of actors counted (those
    with a valid final ground-truth point)."""
    _check_trajectories(modes, target, valid)
    modes, p = top_k_modes(modes, probs, k)
    fde, final = per_sample_errors(modes, target, valid, "final")  # [B, k]; [B] actors with a final point
    ade, _ = per_sample_errors(modes, target, valid, "avg")  # [B, k]
    pick = fde.argmin(1)[:, None]
    min_fde, min_ade, p_best = fde.gather(1, pick)[:, 0], ade.gather(1, pick)[:, 0], p.double().gather(1, pick)[:, 0]
    per_actor = {"min_ade": min_ade, "min_fde": min_fde, "miss_rate": (min_fde > miss_threshold).double(),
                 "brier_min_fde": min_fde + (1.0 - p_best) ** 2}
    return {key: v[final].sum() for key, v in per_actor.items()}, final.sum()


def forecasting_metrics(
    modes: Tensor, probs: Tensor, target: Tensor, valid: Tensor | None = None, k: int = 6,
    miss_threshold: float = MISS_THRESHOLD,
) -> dict[str, Tensor]:
    """minADE_k, minFDE_k, miss rate and brier-minFDE_k over a batch (module docstring), averaged over the
    actors with a valid final point. ``modes [B, M, T, 2]``, ``probs [B, M]``, ``target [B, T, 2]``,
    ``valid [B, T]``; ``k <= M``."""
    sums, count = _forecasting_update(modes, probs, target, valid, k, miss_threshold)
    return {key: _mean_compute(v, count) for key, v in sums.items()}


def drivable_area_compliance(inside: Tensor) -> Tensor:
    """Argoverse's DAC: the share of modes whose every point lies in the map's drivable area.

    ``inside [B, K, T]`` bool (point t of mode k of actor b is in the drivable area) -> scalar in [0, 1],
    over all B * K modes, unweighted by probability.

    >>> inside = torch.tensor([[[True, True], [True, False]]])  # mode 1 leaves the road at its 2nd point
    >>> float(drivable_area_compliance(inside))
    0.5
    """
    if inside.ndim != 3:
        raise ValueError(f"inside must be [B, K, T], got {tuple(inside.shape)}")
    return inside.all(dim=-1).double().mean()

