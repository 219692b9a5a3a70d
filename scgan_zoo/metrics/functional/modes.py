"""From N generator samples to K weighted modes, for the leaderboards that score a few modes with
probabilities (Argoverse 2: K = 6, Waymo: 6) rather than samples.

`samples_to_modes(samples [B, N, T, 2], k)` clusters the samples by their endpoints and returns
``modes [B, k, T, 2]`` and ``probs [B, k]`` (summing to 1). Every generative model of the zoo has the
``generator(batch, num_samples=N)`` API, so ``samples_to_modes(model.generator(batch, num_samples=60), 6)``
works for all of them.

Methods:

* ``"kmeans"`` (default): k-means over the endpoints (Lloyd's iterations, initialized by farthest-point
  selection from the sample closest to the mean endpoint, so it is deterministic); a mode is the mean of
  its cluster's full trajectories, its probability the cluster's share of the samples.
* ``"farthest"``: the k samples picked by farthest-point selection are the modes (real samples, never an
  average of two ways around an obstacle); every sample counts for its nearest pick, which sets the
  probabilities.

`joint_samples_to_modes(samples [B, A, N, T, 2], k)` does the same for A agents at once (joint modes, for
the multi-agent leaderboards), clustering by the A endpoints together.

When fewer than k samples differ (a collapsed generator) the extra modes repeat a sample with
probability 0.

>>> s = torch.tensor([0.0, 0.1, 0.2, 10.0])[None, :, None, None] * torch.tensor([1.0, 0.0])  # [1, 4, 1, 2]
>>> modes, probs = samples_to_modes(s, 2)
>>> [round(x, 3) for x in modes[0, :, 0, 0].tolist()], probs[0].tolist()
([0.1, 10.0], [0.75, 0.25])
"""

from __future__ import annotations

from typing import Literal

import torch
from torch import Tensor

ModeMethod = Literal["kmeans", "farthest"]


def farthest_point_indices(points: Tensor, k: int) -> Tensor:
    """``k`` indices ``[B, k]`` into ``points [B, N, D]`` by farthest-point selection, starting from the
    point closest to the mean (ties: the lower index)."""
    B, N, _ = points.shape
    start = torch.linalg.vector_norm(points - points.mean(1, keepdim=True), dim=-1).argmin(1)  # [B]
    chosen = [start]
    dist = torch.linalg.vector_norm(points - points[torch.arange(B), start][:, None], dim=-1)  # [B, N]
    for _ in range(1, k):
        nxt = dist.argmax(1)
        chosen.append(nxt)
        dist = torch.minimum(dist, torch.linalg.vector_norm(points - points[torch.arange(B), nxt][:, None], dim=-1))
    return torch.stack(chosen, dim=1)


def _assign(points: Tensor, centres: Tensor) -> Tensor:
    """Nearest centre ``[B, N]`` of each point ``[B, N, D]`` among ``centres [B, k, D]``."""
    return torch.cdist(points, centres).argmin(-1)


def samples_to_modes(
    samples: Tensor, k: int, method: ModeMethod = "kmeans", iterations: int = 10
) -> tuple[Tensor, Tensor]:
    """``k`` modes ``[B, k, T, 2]`` and their probabilities ``[B, k]`` from ``samples [B, N, T, 2]`` (N >= k);
    see the module docstring. The modes are ordered by decreasing probability."""
    if samples.ndim != 4 or samples.shape[-1] != 2:
        raise ValueError(f"samples must be [B, N, T, 2], got {tuple(samples.shape)}")
    B, N, T, _ = samples.shape
    if not 1 <= k <= N:
        raise ValueError(f"k must be in [1, N = {N}] (the number of samples), got {k}")
    if method not in ("kmeans", "farthest"):
        raise ValueError(f"method must be 'kmeans' or 'farthest', got {method!r}")
    return _cluster_modes(samples, samples[:, :, -1].double(), k, method, iterations)


def joint_samples_to_modes(
    samples: Tensor, k: int, method: ModeMethod = "kmeans", iterations: int = 10
) -> tuple[Tensor, Tensor]:
    """``k`` joint modes ``[B, k, A, T, 2]`` of A agents and their probabilities ``[B, k]`` from ``samples
    [B, A, N, T, 2]``, sample n of every agent being one joint future (the multi-agent leaderboards): as
    `samples_to_modes`, clustering the N joint samples by all A endpoints at once (a point of 2A coordinates),
    so that mode j of every agent is the same cluster of joint samples."""
    if samples.ndim != 5 or samples.shape[-1] != 2:
        raise ValueError(f"samples must be [B, A, N, T, 2], got {tuple(samples.shape)}")
    B, A, N, T, _ = samples.shape
    if not 1 <= k <= N:
        raise ValueError(f"k must be in [1, N = {N}] (the number of samples), got {k}")
    if method not in ("kmeans", "farthest"):
        raise ValueError(f"method must be 'kmeans' or 'farthest', got {method!r}")
    joint = samples.transpose(1, 2).reshape(B, N, A * T, 2)  # one trajectory of A * T points per joint sample
    ends = samples[:, :, :, -1].transpose(1, 2).reshape(B, N, 2 * A).double()
    modes, probs = _cluster_modes(joint, ends, k, method, iterations)
    return modes.reshape(B, k, A, T, 2), probs


def _cluster_modes(samples: Tensor, ends: Tensor, k: int, method: ModeMethod, iterations: int) -> tuple[Tensor, Tensor]:
    """Modes ``[B, k, P, 2]`` and probabilities ``[B, k]`` of ``samples [B, N, P, 2]`` clustered by their points
    ``ends [B, N, D]`` (float64), by decreasing probability."""
    B, N = samples.shape[:2]
    rows = torch.arange(B, device=samples.device)[:, None]
    picks = farthest_point_indices(ends, k)  # [B, k]
    if method == "farthest":
        modes = samples[rows, picks]  # [B, k, T, 2]
        labels = _assign(ends, ends[rows, picks])
    else:
        centres = ends[rows, picks]
        for _ in range(iterations):
            labels = _assign(ends, centres)
            onehot = torch.nn.functional.one_hot(labels, k).double()  # [B, N, k]
            size = onehot.sum(1)  # [B, k]
            moved = torch.einsum("bnk,bnd->bkd", onehot, ends) / size.clamp_min(1)[..., None]
            centres = torch.where(size[..., None] > 0, moved, centres)  # an empty cluster keeps its centre
        labels = _assign(ends, centres)
        onehot = torch.nn.functional.one_hot(labels, k).double()
        size = onehot.sum(1)
        # in float64, so that a cluster of identical samples has exactly that sample as its mode
        mean = (torch.einsum("bnk,bntd->bktd", onehot, samples.double()) / size.clamp_min(1)[..., None, None])
        modes = torch.where(size[..., None, None] > 0, mean.to(samples.dtype), samples[rows, picks])
    probs = torch.nn.functional.one_hot(labels, k).sum(1).to(samples.dtype) / N  # [B, k]
    order = probs.argsort(dim=1, descending=True, stable=True)
    return modes[rows, order], probs.gather(1, order)
