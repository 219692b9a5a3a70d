"""PacGAN packing (Lin et al. 2018) for the zoo's critics: ``m`` samples scored jointly as one pack.

A packed critic keeps the zoo's critic interface, ``critic(batch, traj [B, T, 2]) -> [B]``: the rows of a batch
are taken in order, ``m`` at a time, as packs (rows ``p*m .. p*m + m - 1`` form pack ``p``; training batches are
shuffled, so a pack is ``m`` independent (condition, future) pairs), each pack gets one score, and every row
carries the score of its pack. A mean of the row scores is then the mean of the pack scores, so the critic and
generator losses need no change; the gradient penalty is taken per pack (`tasks.losses.packed_gradient_penalty`),
and a pack counts only when all its rows do (`tasks.losses.pack_weight`). Since packs are consecutive rows, a
packed critic must be called on rows of one kind (all real or all generated): a call on real and generated
trajectories concatenated would mix them in a pack unless each part is a whole number of packs.

The pairs of a pack have different conditions: a condition has one observed future, so the real packs cannot
hold m futures of one condition. PacGAN's argument is about the joint distribution of m independent samples and
holds for the (condition, future) pairs as well: m copies of a collapsed generator's pairs are further from the
real m-tuples (in total variation) than one is from one.

When ``B`` is not a multiple of ``m``, the last pack is completed with the batch's first rows (`pack_index`);
the rows of that incomplete pack are marked by `complete_rows` so losses can leave them out.
"""

from __future__ import annotations

import torch
from torch import Tensor


def check_packing(name: str, packing: int) -> int:
    """``packing`` as an int >= 1, or a ValueError naming ``name``."""
    if int(packing) != packing or packing < 1:
        raise ValueError(f"{name}: packing must be an integer >= 1, got {packing!r}")
    return int(packing)


def num_packs(batch_size: int, packing: int) -> int:
    """Packs of ``packing`` rows a batch of ``batch_size`` rows makes (the last one completed if needed)."""
    return -(-batch_size // packing)


def pack_index(batch_size: int, packing: int, device: torch.device | None = None) -> Tensor:
    """Row of the batch at each place of the packs, ``[num_packs * packing]`` (long): ``0, 1, ..., B-1``, then
    ``0, 1, ...`` again to complete the last pack."""
    return torch.arange(num_packs(batch_size, packing) * packing, device=device) % batch_size


def pack(x: Tensor, packing: int) -> Tensor:
    """Rows ``[B, C, ...]`` -> packs ``[P, packing * C, ...]``: the ``packing`` rows of a pack concatenated along
    dim 1 (pack ``p``'s channels ``j*C .. (j+1)*C - 1`` are row ``p*packing + j``).

    >>> pack(torch.arange(6.0).view(3, 2), 2)
    tensor([[0., 1., 2., 3.],
            [4., 5., 0., 1.]])
    """
    if packing == 1:
        return x
    B = x.shape[0]
    rows = x[pack_index(B, packing, x.device)]
    return rows.reshape(-1, packing * x.shape[1], *x.shape[2:])


def unpack_scores(scores: Tensor, batch_size: int, packing: int) -> Tensor:
    """Pack scores ``[P]`` -> row scores ``[B]``: every row carries its own pack's score."""
    return scores.repeat_interleave(packing)[:batch_size]


def complete_rows(batch_size: int, packing: int, device: torch.device | None = None) -> Tensor:
    """Bool ``[B]``: the rows in a pack made of ``packing`` distinct rows (all but those of a completed last pack)."""
    return torch.arange(batch_size, device=device) < (batch_size // packing) * packing
