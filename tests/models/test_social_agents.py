"""The Social models' view of a batch: agents without the batch's padding rows, velocities across gaps."""

from __future__ import annotations

import torch

from scgan_zoo.models.social_agents import agent_tracks, history_times, masked_velocities, rotate
from tests.conftest import random_batch


def test_agent_tracks_drop_the_batchs_padding_rows_only():
    batch = random_batch(2, max_neighbors=4, seed=3)
    batch.neighbors_valid.zero_()
    batch.neighbors_valid[1, 2, -1] = True  # neighbour row 2 observed once, in the second sample
    pos, valid = agent_tracks(batch)
    assert pos.shape[1] == valid.shape[1] == 2  # the target and row 2
    torch.testing.assert_close(pos[1, 1, -1], batch.neighbors[1, 2, -1, :2])
    assert not valid[0, 1].any() and valid[1, 1].sum() == 1


def test_masked_velocities_bridge_gaps():
    pos = torch.tensor([[0.0, 0.0], [9.0, 9.0], [2.0, 0.0], [3.0, 1.0]])
    valid = torch.tensor([True, False, True, True])
    vel, defined = masked_velocities(pos, valid, torch.tensor([0.0, 0.1, 0.2, 0.3]))
    assert defined.tolist() == [False, True, True]
    torch.testing.assert_close(vel, torch.tensor([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]]))



def test_history_times_end_at_zero_spaced_by_dt():
    torch.testing.assert_close(history_times(4, 0.4), torch.tensor([-1.2, -0.8, -0.4, 0.0]))


def test_rotate_takes_one_angle_per_leading_index():
    """``angle [B]`` or ``[B, A]``: each point turned counter-clockwise by its own row's angle (hand values)."""
    xy = torch.tensor([[[1.0, 0.0], [0.0, 2.0]], [[3.0, 1.0], [1.0, 1.0]]])  # [2, 2, 2]
    half_pi = torch.tensor(torch.pi / 2)
    by_row = rotate(xy, torch.stack((half_pi, -half_pi)))
    torch.testing.assert_close(by_row, torch.tensor([[[0.0, 1.0], [-2.0, 0.0]], [[1.0, -3.0], [1.0, -1.0]]]),
                               atol=1e-6, rtol=0)
    by_point = rotate(xy, torch.tensor([[0.0, torch.pi], [torch.pi / 2, 0.0]]))
    torch.testing.assert_close(by_point, torch.tensor([[[1.0, 0.0], [0.0, -2.0]], [[-1.0, 3.0], [1.0, 1.0]]]),
                               atol=1e-6, rtol=0)
