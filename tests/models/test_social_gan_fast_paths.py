"""Social-GAN's fast path (issue 28 item 2) computes the function of the path it replaces: sgan-frame batches of
whole windows encoded once per pedestrian."""

from __future__ import annotations

import torch

from scgan_zoo.models.social_agents import group_members
from scgan_zoo.models.social_gan import SocialGANGenerator
from scgan_zoo.schema import ETH_UCY_LAYOUT
from tests.models._social import window_batch


def generator(**kw) -> SocialGANGenerator:
    args = {"embedding_dim": 8, "encoder_hidden_dim": 12, "decoder_hidden_dim": 12, "mlp_dim": 16,
            "bottleneck_dim": 8, "pool_mlp_dim": 16, "noise_dim": 4, "time_layout": ETH_UCY_LAYOUT}
    return SocialGANGenerator(**{**args, **kw})


def test_group_members_lists_each_rows_group():
    members = group_members(torch.tensor([5, 3, 5, 5, 3, 8]))
    assert members.tolist() == [[0, 2, 3], [1, 4, -1], [0, 2, 3], [0, 2, 3], [1, 4, -1], [5, -1, -1]]


def test_window_encoding_is_the_per_sample_encoding():
    batch, _, _ = window_batch((4, 3, 1, 2), seed=3)
    torch.manual_seed(0)
    gen = generator(input_frame="sgan")
    assert gen.window_members(batch) is not None
    noise = torch.randn(len(batch), 3, 4)
    fast = gen(batch, noise=noise)
    g_fast = torch.autograd.grad(fast.square().sum(), list(gen.parameters()))
    gen.window_members = lambda batch: None  # the per-sample path: every sample's agents encoded
    slow = gen(batch, noise=noise)
    g_slow = torch.autograd.grad(slow.square().sum(), list(gen.parameters()))
    torch.testing.assert_close(fast, slow, atol=1e-5, rtol=1e-5)
    for a, b in zip(g_fast, g_slow, strict=True):
        torch.testing.assert_close(a, b, atol=1e-4, rtol=1e-4)


def test_window_encoding_only_where_the_batch_holds_whole_windows_in_sgans_frame():
    batch, _, _ = window_batch((3, 2))
    gen = generator(input_frame="sgan")
    assert gen.window_members(batch).tolist() == [0, 0, 0, 1, 1]
    assert gen.window_members(batch[0:4]) is None  # window 1 split: its pedestrian's neighbour is not in the batch
    assert generator().window_members(batch) is None  # the actor frame: inputs differ per sample
    assert generator(input_frame="sgan", pool_every_timestep=True).window_members(batch) is None
    moved = window_batch((3, 2))[0]
    moved.neighbors[0, 0, :, :2] += 0.5  # a neighbour that is none of its window's samples
    assert gen.window_members(moved) is None
    partial = window_batch((3, 2))[0]
    partial.neighbors_valid[1, 0, 0] = False
    assert gen.window_members(partial) is None
