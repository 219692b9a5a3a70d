"""Social-LSTM: pooling geometry, the bivariate Gaussian, likelihood, shapes, masking, sampling, world axes and
window teacher forcing."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
import torch
from torch.distributions import MultivariateNormal

from scgan_zoo.models import create_model
from scgan_zoo.models.social_agents import rotate
from scgan_zoo.models.social_lstm import (
    SocialLSTM,
    bivariate_gaussian_nll,
    embedded_social_tensor,
    sample_bivariate_gaussian,
    social_grid_cells,
    social_tensor,
)
from scgan_zoo.schema import ETH_UCY_LAYOUT
from tests.conftest import random_batch
from tests.models._social import batch_with_neighbor, no_neighbor_batch, window_batch


def tiny_lstm(**kw) -> SocialLSTM:
    return SocialLSTM(**{"embedding_dim": 8, "hidden_dim": 12, "grid_size": 4, "neighborhood_size": 16.0, **kw})



def test_bivariate_nll_hand_value():
    # x - mu = (1, 2), sigma = (1, 2), rho = 0.5: z = (1, 1), quadratic form 1 / 0.75
    # log(2 pi) + log 2 + 0.5 log 0.75 + 0.5 / 0.75 = 3.0538498775
    nll = bivariate_gaussian_nll(torch.tensor([1.0, 2.0]), torch.zeros(2), torch.tensor([1.0, 2.0]), torch.tensor(0.5))
    assert nll.item() == pytest.approx(3.0538498775, abs=1e-6)


def test_bivariate_nll_matches_torch_distribution():
    g = torch.Generator().manual_seed(0)
    x, mu = torch.randn(50, 2, generator=g), torch.randn(50, 2, generator=g)
    sigma = torch.rand(50, 2, generator=g) + 0.2
    rho = torch.rand(50, generator=g) * 1.8 - 0.9
    cov = torch.stack(
        (torch.stack((sigma[:, 0] ** 2, rho * sigma[:, 0] * sigma[:, 1]), -1),
         torch.stack((rho * sigma[:, 0] * sigma[:, 1], sigma[:, 1] ** 2), -1)), -2
    )
    ref = -MultivariateNormal(mu.double(), covariance_matrix=cov.double()).log_prob(x.double())
    torch.testing.assert_close(bivariate_gaussian_nll(x, mu, sigma, rho).double(), ref, rtol=1e-5, atol=1e-5)


def test_bivariate_samples_have_the_requested_moments():
    torch.manual_seed(0)
    n = 40000
    mu, sigma, rho = torch.tensor([1.0, -2.0]), torch.tensor([0.5, 2.0]), torch.tensor(-0.6)
    s = sample_bivariate_gaussian(mu.expand(n, 2), sigma.expand(n, 2), rho.expand(n))
    torch.testing.assert_close(s.mean(0), mu, atol=0.03, rtol=0)
    torch.testing.assert_close(s.std(0), sigma, atol=0.03, rtol=0)
    assert torch.corrcoef(s.T)[0, 1].item() == pytest.approx(-0.6, abs=0.02)


def test_grid_cells_hand_computed():
    # 8 m grid, 4 x 4 cells of 2 m; cells counted from the (-4, -4) corner, index = ix * 4 + iy
    rel = torch.tensor([[3.0, -1.0], [-4.0, 3.99], [0.0, 0.0], [4.0, 0.0], [0.0, -4.01]])
    cell, inside = social_grid_cells(rel, 8.0, 4)
    assert inside.tolist() == [True, True, True, False, False]
    assert cell[:3].tolist() == [3 * 4 + 1, 0 * 4 + 3, 2 * 4 + 2]


def test_social_tensor_sums_hidden_states_per_cell():
    pos = torch.tensor([[[0.0, 0.0], [3.0, -1.0], [3.5, -0.5]]])
    hidden = torch.tensor([[[1.0, 0.0], [0.0, 10.0], [100.0, 0.0]]])
    present = torch.ones(1, 3, dtype=torch.bool)
    t = social_tensor(pos, hidden, present, 8.0, 4)
    expected = torch.zeros(1, 3, 16, 2)
    expected[0, 0, 13] = hidden[0, 1] + hidden[0, 2]  # both at ix 3, iy 1 of agent 0
    expected[0, 1, 2] = hidden[0, 0]  # agent 0 at rel (-3, 1) of agent 1: ix 0, iy 2
    expected[0, 1, 10] = hidden[0, 2]  # agent 2 at rel (0.5, 0.5): ix 2, iy 2
    expected[0, 2, 2] = hidden[0, 0]  # agent 0 at rel (-3.5, 0.5): ix 0, iy 2
    expected[0, 2, 5] = hidden[0, 1]  # agent 1 at rel (-0.5, -0.5): ix 1, iy 1
    torch.testing.assert_close(t, expected)
    present[0, 2] = False
    t = social_tensor(pos, hidden, present, 8.0, 4)
    expected[0, 0, 13] = hidden[0, 1]
    expected[0, 1, 10] = 0
    expected[0, 2] = 0
    torch.testing.assert_close(t, expected)


def test_embedded_social_tensor_is_the_dense_embedding_with_its_gradients():
    g = torch.Generator().manual_seed(0)
    B, A, H, grid = 3, 6, 5, 4
    pos = torch.rand(B, A, 2, generator=g) * 10  # some pairs inside the 8 m grid, some outside
    hidden = torch.randn(B, A, H, generator=g, requires_grad=True)
    present = torch.rand(B, A, generator=g) > 0.3
    embedding = torch.nn.Linear(grid * grid * H, 7)
    weight = torch.randn(B, A, 7, generator=g)
    dense = embedding(social_tensor(pos, hidden, present, 8.0, grid).flatten(2))
    dense_grads = torch.autograd.grad((dense * weight).sum(), (hidden, embedding.weight, embedding.bias))
    sparse = embedded_social_tensor(pos, hidden, present, 8.0, grid, embedding)
    sparse_grads = torch.autograd.grad((sparse * weight).sum(), (hidden, embedding.weight, embedding.bias))
    torch.testing.assert_close(sparse, dense)
    for a, b in zip(sparse_grads, dense_grads, strict=True):
        torch.testing.assert_close(a, b)
    far = embedded_social_tensor(pos * 100, hidden, present, 8.0, grid, embedding)  # nobody in any grid
    torch.testing.assert_close(far, embedding.bias.expand(B, A, 7))


@pytest.mark.parametrize("make", [no_neighbor_batch, batch_with_neighbor, lambda: random_batch(3, max_neighbors=4)])
def test_social_lstm_shapes(make):
    batch = make()
    B = batch.future.shape[0]
    model = tiny_lstm()
    assert model(batch, num_samples=5).shape == (B, 5, 8, 2)
    assert model(batch, mean=True).shape == (B, 1, 8, 2)
    nll = model.nll(batch)
    assert nll.dim() == 0 and torch.isfinite(nll)
    with pytest.raises(ValueError, match="mean=True"):
        model(batch, num_samples=2, mean=True)


def _constant_gaussian(model: SocialLSTM, mu, sigma, rho) -> None:
    with torch.no_grad():
        model.output.weight.zero_()
        model.output.bias.copy_(
            torch.tensor([mu[0], mu[1], math.log(sigma[0]), math.log(sigma[1]), math.atanh(rho / (1 - 1e-4))])
        )


def test_social_lstm_nll_matches_hand_computation_for_a_known_gaussian():
    batch = random_batch(3, max_neighbors=2)
    batch.future_valid[1, 5:] = False
    model = tiny_lstm()
    mu, sigma, rho = (1.5, -0.2), (0.7, 1.3), 0.4
    _constant_gaussian(model, mu, sigma, rho)
    cov = torch.tensor([[sigma[0] ** 2, rho * sigma[0] * sigma[1]], [rho * sigma[0] * sigma[1], sigma[1] ** 2]])
    ref_dist = MultivariateNormal(torch.tensor(mu, dtype=torch.float64), covariance_matrix=cov.double())
    fut = batch.future.double()
    disp = torch.diff(torch.cat((torch.zeros(3, 1, 2, dtype=torch.float64), fut), dim=1), dim=1)
    valid = batch.future_valid
    ref = -ref_dist.log_prob(disp)[valid].mean()
    assert model.nll(batch).item() == pytest.approx(ref.item(), rel=1e-4)
    # the mean roll-out of a constant Gaussian is k * mu
    expected = torch.arange(1, 9, dtype=torch.float32)[:, None] * torch.tensor(mu)
    torch.testing.assert_close(model(batch, mean=True)[:, 0], expected.expand(3, 8, 2))


def test_social_lstm_nll_ignores_unobserved_future_points():
    batch = random_batch(2, max_neighbors=2)
    model = tiny_lstm()
    batch.future_valid[:, 3] = False
    before = model.nll(batch)
    batch.future[:, 3] += 50.0
    torch.testing.assert_close(model.nll(batch), before)
    batch.future[:, 4] += 1.0
    assert not torch.allclose(model.nll(batch), before)


def test_social_lstm_nll_decreases_with_training():
    torch.manual_seed(0)
    batch = random_batch(4, max_neighbors=2)
    model = tiny_lstm()
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    losses = []
    for _ in range(8):
        loss = model.nll(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < losses[0] - 0.5


def test_social_lstm_uses_valid_neighbors_only():
    torch.manual_seed(0)
    model = tiny_lstm()
    batch = batch_with_neighbor()
    base = model(batch, mean=True)
    moved = batch.apply(torch.clone)
    moved.neighbors[:, 0, :, 1] = -3.0  # another cell of the target's grid
    assert not torch.allclose(model(moved, mean=True), base)
    padded = batch.apply(torch.clone)
    padded.neighbors[:, 1:] = torch.randn_like(padded.neighbors[:, 1:]) * 3
    assert torch.equal(model(padded, mean=True), base)
    trimmed = replace(batch, neighbors=batch.neighbors[:, :1], neighbors_valid=batch.neighbors_valid[:, :1])
    torch.testing.assert_close(model(trimmed, mean=True), base)  # padding rows contribute nothing


def test_social_lstm_samples_differ():
    torch.manual_seed(0)
    s = tiny_lstm()(random_batch(2), num_samples=4)
    assert not torch.allclose(s[:, 0], s[:, 1])


def test_registry_entry():
    lstm = create_model("social_lstm", hidden_dim=16)
    assert isinstance(lstm, SocialLSTM) and lstm.hidden_dim == 16 and lstm.embedding_dim == 64


def test_bad_batches_name_the_field():
    model = tiny_lstm()
    batch = random_batch(2)
    with pytest.raises(ValueError, match="neighbors"):
        model(replace(batch, neighbors=None, neighbors_valid=None))
    with pytest.raises(ValueError, match="neighbors"):
        replace(batch, neighbors=batch.neighbors[:, :, :3])


# --- frame="world" and teacher_forcing="window" (issue 28: the original's grid axes and joint training) -------


def _world_lstm(**kw) -> SocialLSTM:
    torch.manual_seed(0)
    return tiny_lstm(time_layout=ETH_UCY_LAYOUT, **kw)


def test_world_frame_predictions_do_not_depend_on_the_targets_headings():
    """On world axes the same world scene gives the same world futures whatever the actor frames' headings; on
    the actor frame's axes the grid turns with the target, so it does not."""
    h1, h2 = torch.tensor([0.3, -2.0, 1.1, 2.9, -0.7]), torch.tensor([-1.4, 0.5, 3.0, -2.5, 0.1])
    (b1, world, _), (b2, _, _) = window_batch((3, 2), seed=4, headings=h1), window_batch((3, 2), seed=4, headings=h2)
    S = ETH_UCY_LAYOUT.history_steps

    def world_futures(model: SocialLSTM, batch, headings):
        traj = model(batch, mean=True)[:, 0]  # [B, T, 2] actor frame
        return rotate(traj, headings) + world[:, S - 1, None]

    for frame, same in (("world", True), ("actor", False)):
        model = _world_lstm(frame=frame)
        f1, f2 = world_futures(model, b1, h1), world_futures(model, b2, h2)
        assert torch.allclose(f1, f2, atol=1e-4) is same, frame
        n1, n2 = model.nll(b1), model.nll(b2)
        assert torch.allclose(n1, n2, atol=1e-5) is same, frame


def test_window_teacher_forcing_scores_every_pedestrian_teacher_forced_in_one_roll_out():
    """The window NLL equals, per pedestrian, a roll-out of its own sample built from the world tracks (itself
    and its window's others, world axes, every one on its ground truth), averaged over the pedestrians' steps."""
    sizes = (3, 1, 2)
    batch, world, members = window_batch(sizes, seed=2)
    model = _world_lstm(frame="world", teacher_forcing="window")
    with torch.no_grad():  # neighbours that matter (at initialization the pooled term is small)
        model.tensor_embedding.weight.mul_(30.0)
    got = model.nll(batch)
    S = ETH_UCY_LAYOUT.history_steps
    per_target = []
    for b, others in enumerate(members):
        agents = [b, *others]
        tracks = world[agents] - world[b, S - 1]  # [A, S + T, 2]: world axes, the target at the origin
        pos, fut = tracks[None, :, :S], tracks[None, :, S:]
        valid = torch.ones(1, len(agents), S, dtype=torch.bool)
        h, c = model._encode(pos, valid)
        teach = torch.ones(1, len(agents), fut.shape[2], dtype=torch.bool)
        _, nll = model._decode(h, c, pos[:, :, -1], teach[:, :, 0], "mean", fut, teach)
        per_target.append(nll[0, 0])
    torch.testing.assert_close(got, torch.stack(per_target).mean(), atol=1e-5, rtol=1e-5)
    # Every pedestrian is scored: the target-forced NLL (neighbours on their means) is another number.
    model.eval()
    assert not torch.allclose(model.nll(batch), got, atol=1e-4)


def test_window_teacher_forcing_of_a_lone_pedestrian_is_the_targets_nll():
    batch, _, _ = window_batch((1, 1), seed=6)
    joint = _world_lstm(frame="world", teacher_forcing="window")
    alone = _world_lstm(frame="world")
    torch.testing.assert_close(joint.nll(batch), alone.nll(batch), atol=1e-6, rtol=1e-6)


def test_window_teacher_forcing_refuses_a_training_batch_that_is_not_whole_windows():
    batch, _, _ = window_batch((3, 2), seed=1)
    model = _world_lstm(frame="world", teacher_forcing="window")
    with pytest.raises(ValueError, match="batches of whole windows"):
        model.nll(batch[0:4])  # window 1 split
    model.eval()  # evaluation's nll is the target's
    assert torch.isfinite(model.nll(batch[0:4]))


def test_window_teacher_forcing_needs_world_axes_and_options_are_checked():
    with pytest.raises(ValueError, match="frame='world'"):
        tiny_lstm(teacher_forcing="window")
    with pytest.raises(ValueError, match="frame must be one of"):
        tiny_lstm(frame="image")
    with pytest.raises(ValueError, match="teacher_forcing must be one of"):
        tiny_lstm(teacher_forcing="all")
