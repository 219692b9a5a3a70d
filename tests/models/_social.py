"""Batches for the Social models' tests: one observed static neighbour, or none."""

from __future__ import annotations

import math
from dataclasses import replace

import torch

from scgan_zoo.batch import Batch
from scgan_zoo.schema import ETH_UCY_LAYOUT
from tests.conftest import random_batch, random_batch_dict


def batch_with_neighbor(B: int = 2, N: int = 3) -> Batch:
    """Neighbour 0 observed and static at (5, 2) m, the other rows padding."""
    batch = random_batch(B, max_neighbors=N, seed=1)
    batch.neighbors.zero_()
    batch.neighbors_valid.zero_()
    batch.neighbors[:, 0, :, 0] = 5.0
    batch.neighbors[:, 0, :, 1] = 2.0
    batch.neighbors_valid[:, 0] = True
    return batch


def no_neighbor_batch(B: int = 2) -> Batch:
    batch = random_batch(B, max_neighbors=3)
    return replace(batch, neighbors=batch.neighbors[:, :0], neighbors_valid=batch.neighbors_valid[:, :0])


def window_batch(sizes: tuple[int, ...] = (3, 2), seed: int = 0, headings: torch.Tensor | None = None,
                 ) -> tuple[Batch, torch.Tensor, list[list[int]]]:
    """A batch of whole windows of the ETH/UCY layout made from world tracks, as `scgan_zoo.data.windows` makes them:
    one sample per pedestrian, in its actor frame at t_c (``headings [B]``, rad; random by default), its
    neighbours the window's other pedestrians (histories), ``meta`` with the window and the actor frame.
    Returns ``(batch, world [B, S + T, 2], members)``: row ``b``'s world track and, per sample, the rows of its
    neighbour slots in order."""
    g = torch.Generator().manual_seed(seed)
    S, T = ETH_UCY_LAYOUT.history_steps, ETH_UCY_LAYOUT.future_steps
    B, N = sum(sizes), max(sizes) - 1
    start = torch.rand(B, 1, 2, generator=g) * 8
    vel = torch.randn(B, 1, 2, generator=g) * 0.5 + torch.randn(B, S + T, 2, generator=g) * 0.05
    world = start + torch.cumsum(vel, dim=1) * ETH_UCY_LAYOUT.history_dt
    if headings is None:
        headings = (torch.rand(B, generator=g) * 2 - 1) * math.pi
    d = random_batch_dict(B, max_neighbors=N, layout=ETH_UCY_LAYOUT, seed=seed)
    window = [w for w, n in enumerate(sizes) for _ in range(n)]

    def to_actor(p: torch.Tensor, b: int) -> torch.Tensor:
        c, s = math.cos(float(headings[b])), math.sin(float(headings[b]))
        q = p - world[b, S - 1]
        return torch.stack((c * q[..., 0] + s * q[..., 1], -s * q[..., 0] + c * q[..., 1]), dim=-1)

    history, neighbors = torch.zeros(B, S, 6), torch.zeros(B, N, S, 6)
    neighbors_valid, members = torch.zeros(B, N, S, dtype=torch.bool), []
    future = torch.zeros(B, T, 2)
    for b in range(B):
        history[b, :, :2] = to_actor(world[b, :S], b)
        future[b] = to_actor(world[b, S:], b)
        others = [j for j in range(B) if window[j] == window[b] and j != b]
        members.append(others)
        for k, j in enumerate(others):
            neighbors[b, k, :, :2] = to_actor(world[j, :S], b)
            neighbors_valid[b, k] = True
    d.update(history=history, future=future, neighbors=neighbors, neighbors_valid=neighbors_valid,
             history_valid=torch.ones(B, S, dtype=torch.bool), future_valid=torch.ones(B, T, dtype=torch.bool))
    for b, m in enumerate(d["meta"]):
        m.update(window=f"scene:{window[b]}", origin_world=world[b, S - 1].tolist(), heading_world=float(headings[b]))
    return Batch.from_dict(d), world, members
