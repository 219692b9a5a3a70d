"""From samples to weighted modes: cluster means and masses, real samples for "farthest", collapsed input."""

from __future__ import annotations

import pytest
import torch

from scgan_zoo.metrics.functional.modes import farthest_point_indices, joint_samples_to_modes, samples_to_modes
from scgan_zoo.models import create_model


def _two_groups(n_a: int = 6, n_b: int = 2) -> torch.Tensor:
    """[1, n_a + n_b, 3, 2]: straight lines ending near (10, 0) (group a) and near (0, 10) (group b)."""
    g = torch.Generator().manual_seed(0)
    t = torch.tensor([1.0, 2.0, 3.0])[:, None] / 3
    a = t * torch.tensor([10.0, 0.0]) + 0.1 * torch.randn(n_a, 3, 2, generator=g)
    b = t * torch.tensor([0.0, 10.0]) + 0.1 * torch.randn(n_b, 3, 2, generator=g)
    return torch.cat((a, b))[None]


def test_kmeans_modes_are_the_cluster_means_with_their_mass() -> None:
    s = _two_groups()
    modes, probs = samples_to_modes(s, 2)
    torch.testing.assert_close(probs, torch.tensor([[0.75, 0.25]]))  # ordered by probability
    torch.testing.assert_close(modes[0, 0], s[0, :6].mean(0))
    torch.testing.assert_close(modes[0, 1], s[0, 6:].mean(0))


def test_farthest_modes_are_samples_and_count_their_nearest() -> None:
    s = _two_groups()
    modes, probs = samples_to_modes(s, 2, method="farthest")
    for m in modes[0]:
        assert any(torch.equal(m, x) for x in s[0])
    torch.testing.assert_close(probs, torch.tensor([[0.75, 0.25]]))
    idx = farthest_point_indices(torch.tensor([[[0.0, 0.0], [1.0, 0.0], [5.0, 0.0], [2.0, 0.0]]]), 3)
    assert idx.tolist() == [[3, 2, 0]]  # closest to the mean (2, 0), then the farthest, then the farthest left


def test_collapsed_samples_give_one_mode_with_all_the_mass() -> None:
    s = torch.ones(2, 20, 4, 2)
    for method in ("kmeans", "farthest"):
        modes, probs = samples_to_modes(s, 6, method=method)
        assert modes.shape == (2, 6, 4, 2) and torch.equal(modes, torch.ones_like(modes))
        assert probs.tolist() == [[1.0, 0, 0, 0, 0, 0]] * 2


def test_every_zoo_generator_feeds_it(make_batch) -> None:
    batch = make_batch(batch_size=3)
    samples = create_model("constant_velocity").generator(batch, num_samples=8)
    modes, probs = samples_to_modes(samples, 6)
    assert modes.shape == (3, 6, 8, 2)
    torch.testing.assert_close(probs.sum(1), torch.ones(3))


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="k must be in"):
        samples_to_modes(torch.zeros(1, 3, 2, 2), 4)
    with pytest.raises(ValueError, match="method"):
        samples_to_modes(torch.zeros(1, 3, 2, 2), 2, method="dbscan")
    with pytest.raises(ValueError, match=r"\[B, N, T, 2\]"):
        samples_to_modes(torch.zeros(3, 2, 2), 2)


def test_joint_modes_cluster_the_agents_together() -> None:
    """Agent 0 goes one way in samples 0-5 and another in 6-7; agent 1 the reverse split (0-1 / 2-7): the joint
    futures form three clusters (0-1, 2-5, 6-7), which neither agent's own clustering gives."""
    s = _two_groups()[0]  # [8, 3, 2]: samples 0-5 group a, 6-7 group b
    agent1 = torch.cat((s[6:], s[:6]))  # samples 0-1 group b, 2-7 group a
    modes, probs = joint_samples_to_modes(torch.stack((s, agent1))[None], 3)
    torch.testing.assert_close(probs, torch.tensor([[0.5, 0.25, 0.25]]))
    for members in ([2, 3, 4, 5], [0, 1], [6, 7]):  # each cluster is one joint mode: both agents' means, its mass
        assert any(torch.allclose(modes[0, j, 0], s[members].mean(0)) and torch.allclose(modes[0, j, 1], agent1[members].mean(0))
                   and float(probs[0, j]) == len(members) / 8 for j in range(3)), members
    # one agent: the same as samples_to_modes
    single, p1 = samples_to_modes(s[None], 2)
    joint, p2 = joint_samples_to_modes(s[None, None], 2)
    torch.testing.assert_close(joint[:, :, 0], single)
    torch.testing.assert_close(p2, p1)
