"""Bootstrap intervals over scenes for pooled metrics (`scgan_zoo.metrics.scenes.ByScene` records).

A column's value on a split is a pooled ratio, ``sum over scenes of s / sum of c`` (per scene ``s`` and ``c``
from the metric's ``sum_count()``). Its uncertainty from the choice of scenes is estimated by resampling
the *scenes* with replacement (a cluster bootstrap: the actors of one scene are not independent) and pooling
each resample again. For a claim comparing two models over several seeds, one resample of the scenes is
shared by both sides and by every seed, and the statistic is the ratio of the seeds' means (the tables'
numbers), so the interval reflects the test scenes, not the pairing of seeds.

Shapes: ``S`` seeds (runs), ``N`` scenes (the same scenes, in the same order, on both sides), ``R`` resamples.
"""

from __future__ import annotations

import torch
from torch import Tensor


def resample_scenes(num_scenes: int, resamples: int, seed: int = 0) -> Tensor:
    """``[R, N]`` int64: how many times each of ``num_scenes`` scenes is drawn in each of ``resamples``
    resamples of N draws with replacement (rows sum to N), from a generator seeded with ``seed``.

    >>> w = resample_scenes(5, 3)
    >>> w.shape, w.sum(1).tolist()
    (torch.Size([3, 5]), [5, 5, 5])
    """
    if num_scenes < 1 or resamples < 1:
        raise ValueError(f"need at least one scene and one resample, got {num_scenes} scenes, {resamples} resamples")
    gen = torch.Generator().manual_seed(seed)
    idx = torch.randint(num_scenes, (resamples, num_scenes), generator=gen)
    return torch.zeros(resamples, num_scenes, dtype=torch.int64).scatter_add_(1, idx, torch.ones_like(idx))


def pooled_seed_mean(sums: Tensor, counts: Tensor, weights: Tensor) -> Tensor:
    """``[R]``: per resample, the mean over seeds of each seed's pooled value ``(w . s) / (w . c)``.

    ``sums``, ``counts``: ``[S, N]`` per seed and scene; ``weights``: ``[R, N]`` (`resample_scenes`, or a row of
    ones for the value on all scenes). NaN where a seed counted nothing in a resample.
    """
    if sums.ndim != 2 or sums.shape != counts.shape:
        raise ValueError(f"sums and counts must both be [S, N], got {tuple(sums.shape)} and {tuple(counts.shape)}")
    if weights.ndim != 2 or weights.shape[1] != sums.shape[1]:
        raise ValueError(f"weights must be [R, N = {sums.shape[1]}], got {tuple(weights.shape)}")
    w = weights.double()
    return ((w @ sums.double().T) / (w @ counts.double().T)).mean(dim=1)


def bootstrap_ratio(
    left_sums: Tensor, left_counts: Tensor, right_sums: Tensor | None = None, right_counts: Tensor | None = None,
    *, resamples: int = 10_000, level: float = 0.95, seed: int = 0,
) -> tuple[float, float, float]:
    """``(value, low, high)``: the ratio of the seed means of the left and right sides on all scenes (the left
    side's seed mean alone without a right side) and its percentile bootstrap interval at ``level`` over
    ``resamples`` resamples of the scenes, one resample shared by both sides and all seeds.

    ``left_*``: ``[S_left, N]``, ``right_*``: ``[S_right, N]`` (the same N scenes). Resamples in which a side
    counted nothing (NaN) are left out of the interval.

    Two scenes with values 1 and 3 (one actor each): a resample holds them 0, 1 or 2 times (probabilities
    1/4, 1/2, 1/4), so the 95% interval of the mean is [1, 3]:

    >>> bootstrap_ratio(torch.tensor([[1.0, 3.0]]), torch.tensor([[1.0, 1.0]]), resamples=2000)
    (2.0, 1.0, 3.0)
    """
    if not 0 < level < 1:
        raise ValueError(f"level must be in (0, 1), got {level}")
    if (right_sums is None) != (right_counts is None):
        raise ValueError("give both right_sums and right_counts, or neither")
    n = left_sums.shape[-1]
    if right_sums is not None and right_sums.shape[-1] != n:
        raise ValueError(f"both sides must have the same scenes: {n} on the left, {right_sums.shape[-1]} on the right")
    every = torch.ones(1, n, dtype=torch.int64)
    weights = torch.cat((every, resample_scenes(n, resamples, seed)))
    stat = pooled_seed_mean(left_sums, left_counts, weights)
    if right_sums is not None:
        stat = stat / pooled_seed_mean(right_sums, right_counts, weights)
    value, draws = stat[0], stat[1:]
    draws = draws[~torch.isnan(draws)]
    if draws.numel() == 0:
        return float(value), float("nan"), float("nan")
    tail = (1 - level) / 2
    low, high = torch.quantile(draws, torch.tensor([tail, 1 - tail], dtype=draws.dtype)).tolist()
    return float(value), low, high
