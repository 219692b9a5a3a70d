"""The GAN losses against hand computations."""

from __future__ import annotations

import math

import pytest
import torch

from scgan_zoo.tasks.losses import (
    bce_critic_loss,
    bce_generator_loss,
    critic_loss,
    displacement_error,
    diversity_loss,
    generator_loss,
    gradient_penalty,
    pack_weight,
    packed_gradient_penalty,
    score_gradient_norm,
    sgan_variety_loss,
    step_displacement_error,
    variety_loss,
    weighted_mean,
)


def test_weighted_mean_ignores_zero_weights_and_is_zero_without_any() -> None:
    x = torch.tensor([1.0, 2.0, 30.0])
    assert weighted_mean(x, torch.tensor([1.0, 1.0, 0.0])).item() == pytest.approx(1.5)
    assert weighted_mean(x).item() == pytest.approx(11.0)
    assert weighted_mean(x, torch.zeros(3)).item() == 0.0


def test_critic_and_generator_loss_signs() -> None:
    real, fake = torch.tensor([3.0, 5.0]), torch.tensor([-1.0, 0.0])
    # A critic that scores real above fake has a negative loss: E[fake] - E[real] = -0.5 - 4.
    assert critic_loss(real, fake).item() == pytest.approx(-4.5)
    assert critic_loss(fake, real).item() == pytest.approx(4.5)
    assert generator_loss(fake).item() == pytest.approx(0.5)
    w = torch.tensor([0.0, 1.0])
    assert critic_loss(real, fake, w).item() == pytest.approx(0.0 - 5.0)
    assert generator_loss(fake, w).item() == 0.0


@pytest.mark.parametrize("w_scale", [0.3, 1.0, 2.5])
def test_gradient_penalty_of_linear_critic_is_analytic(w_scale: float) -> None:
    g = torch.Generator().manual_seed(0)
    w = (w_scale * torch.randn(8, 2, generator=g)).requires_grad_(True)
    real, fake = torch.randn(5, 8, 2, generator=g), torch.randn(5, 8, 2, generator=g)

    def critic(traj: torch.Tensor) -> torch.Tensor:  # D(o) = w . o: grad_o D = w for every o
        return (traj * w).flatten(1).sum(1)

    gp = gradient_penalty(critic, real, fake)
    norm = w.detach().norm().item()
    assert gp.item() == pytest.approx((norm - 1.0) ** 2, rel=1e-5)
    # create_graph=True: the penalty differentiates into the critic's parameters, d/dw = 2 (|w| - 1) w / |w|.
    (grad_w,) = torch.autograd.grad(gp, w)
    torch.testing.assert_close(grad_w, 2 * (norm - 1.0) * w.detach() / norm, rtol=1e-5, atol=1e-6)


def test_gradient_penalty_evaluates_on_the_interpolates() -> None:
    # D(o) = |o|^2 / 2 has grad_o D = o, so the penalty is (|o~| - 1)^2 at o~ = eps real + (1 - eps) fake.
    real = torch.zeros(3, 8, 2)
    real[..., 0] = 1.0  # |real| = sqrt(8)
    fake = torch.zeros(3, 8, 2)
    eps = torch.tensor([0.0, 0.5, 1.0])
    gp = gradient_penalty(lambda o: 0.5 * (o**2).flatten(1).sum(1), real, fake, epsilon=eps)
    s8 = math.sqrt(8.0)
    expected = [(0.0 - 1) ** 2, (0.5 * s8 - 1) ** 2, (s8 - 1) ** 2]
    assert gp.item() == pytest.approx(sum(expected) / 3, rel=1e-6)
    w = torch.tensor([1.0, 0.0, 1.0])
    gp_w = gradient_penalty(lambda o: 0.5 * (o**2).flatten(1).sum(1), real, fake, weight=w, epsilon=eps)
    assert gp_w.item() == pytest.approx((expected[0] + expected[2]) / 2, rel=1e-6)


def test_gradient_penalty_random_epsilon_lies_in_unit_interval() -> None:
    # With real = 1 and fake = 0 everywhere, D(o) = |o|^2 / 2 gives |o~| = eps sqrt(16): penalty in [1, 9].
    torch.manual_seed(0)
    real, fake = torch.ones(4096, 8, 2), torch.zeros(4096, 8, 2)
    gp = gradient_penalty(lambda o: 0.5 * (o**2).flatten(1).sum(1), real, fake)
    # E[(4 eps - 1)^2] for eps ~ U[0, 1] = 16/3 - 4 + 1 = 7/3.
    assert gp.item() == pytest.approx(7.0 / 3.0, rel=0.05)


def test_gradient_penalty_rejects_mismatched_shapes() -> None:
    with pytest.raises(ValueError, match="real"):
        gradient_penalty(lambda o: o.sum((1, 2)), torch.zeros(2, 8, 2), torch.zeros(3, 8, 2))


def test_displacement_error_masks_points_even_nan() -> None:
    pred = torch.zeros(1, 3, 2)
    target = torch.tensor([[[3.0, 4.0], [0.0, 1.0], [float("nan"), 0.0]]])
    valid = torch.tensor([[True, True, False]])
    assert displacement_error(pred, target, valid).item() == pytest.approx((5.0 + 1.0) / 2)
    assert displacement_error(pred, target, torch.zeros_like(valid)).item() == 0.0


def test_variety_loss_picks_the_best_sample_per_actor() -> None:
    T = 4
    target = torch.zeros(2, T, 2)
    offsets = torch.tensor([[3.0, 1.0, 2.0], [0.5, 4.0, 0.25]])  # each sample k is off by a constant in x
    samples = torch.zeros(2, 3, T, 2)
    samples[..., 0] = offsets[..., None]
    samples.requires_grad_(True)
    valid = torch.ones(2, T, dtype=torch.bool)
    loss, best = variety_loss(samples, target, valid)
    assert best.tolist() == [1, 2]
    assert loss.item() == pytest.approx((1.0 + 0.25) / 2)
    (grad,) = torch.autograd.grad(loss, samples)
    touched = grad.abs().flatten(2).sum(-1) > 0
    assert touched.tolist() == [[False, True, False], [False, False, True]]


def test_variety_loss_masks_unobserved_points_and_actors() -> None:
    T = 3
    target = torch.zeros(2, T, 2)
    target[0, 2] = float("nan")
    samples = torch.zeros(2, 2, T, 2)
    samples[0, 0, :, 1] = torch.tensor([1.0, 1.0, 100.0])  # large error only at the unobserved point
    samples[0, 1, :, 1] = 2.0
    samples[1] = 7.0  # actor 1 has no observed point: left out
    valid = torch.tensor([[True, True, False], [False, False, False]])
    loss, best = variety_loss(samples, target, valid)
    assert best[0].item() == 0
    assert loss.item() == pytest.approx(1.0)
    assert torch.isfinite(loss)


def test_variety_loss_rejects_bad_shapes() -> None:
    with pytest.raises(ValueError, match="samples must be"):
        variety_loss(torch.zeros(2, 8, 2), torch.zeros(2, 8, 2), torch.ones(2, 8, dtype=torch.bool))


def test_step_displacement_error_hand_computed() -> None:
    # steps from the origin: target (1,0),(1,0),(1,0); pred (1,0),(2,0),(0,0) -> step errors 0, 1, -1 in x
    target = torch.tensor([[1.0, 0.0], [2.0, 0.0], [3.0, 0.0]])
    pred = torch.tensor([[1.0, 0.0], [3.0, 0.0], [3.0, 0.0]])
    valid = torch.ones(3, dtype=torch.bool)
    assert step_displacement_error(pred, target, valid).item() == pytest.approx((0 + 1 + 1) / 3)
    # point 1 unobserved: steps 1 (0->1) and 2 (1->2) are undefined; only step 0 counts
    target[1] = float("nan")
    assert step_displacement_error(pred, target, torch.tensor([True, False, True])).item() == pytest.approx(0.0)
    assert step_displacement_error(pred, target, torch.zeros(3, dtype=torch.bool)).item() == 0.0


def test_sgan_variety_loss_sums_each_actors_best_squared_step_error() -> None:
    T = 2
    target = torch.zeros(3, T, 2)
    samples = torch.zeros(3, 2, T, 2)
    samples[:, 0, 0, 0] = torch.tensor([1.0, 3.0, 5.0])  # first step off in x: step errors (a, -a)
    samples[:, 1, 0, 0] = torch.tensor([2.0, 0.5, 5.0])
    samples.requires_grad_(True)
    valid = torch.ones(3, T, dtype=torch.bool)
    valid[2] = False  # actor 2 has no observed point: counts 0
    loss, best = sgan_variety_loss(samples, target, valid)
    # per sample: (a^2 + a^2) / 2 = a^2 -> actor 0: min(1, 4) = 1; actor 1: min(9, 0.25) = 0.25
    assert best[:2].tolist() == [0, 1]
    assert loss.item() == pytest.approx(1.0 + 0.25)  # a sum over actors, not a mean
    (grad,) = torch.autograd.grad(loss, samples)
    touched = grad.abs().flatten(2).sum(-1) > 0
    assert touched.tolist() == [[True, False], [False, True], [False, False]]
    # the ADE form of the same samples is another loss: the mean of the best ADEs (1 / 2 and 0.5 / 2)
    assert variety_loss(samples, target, valid)[0].item() == pytest.approx((0.5 + 0.25) / 2)


def test_the_task_uses_the_named_variety_loss() -> None:
    from scgan_zoo.tasks import TrajectoryGAN

    tiny = dict(embedding_dim=4, encoder_hidden_dim=4, decoder_hidden_dim=6, mlp_dim=4, bottleneck_dim=2,
                pool_mlp_dim=4, noise_dim=2, critic_hidden_dim=4, critic_mlp_dim=4)
    assert TrajectoryGAN(model="social_gan", model_kwargs=tiny).variety_loss_fn is variety_loss
    assert TrajectoryGAN(model="social_gan", model_kwargs=tiny, variety_loss_form="sgan").variety_loss_fn is sgan_variety_loss
    with pytest.raises(ValueError, match="variety_loss_form"):
        TrajectoryGAN(model="social_gan", model_kwargs=tiny, variety_loss_form="l1")


def test_gradient_penalty_returns_the_mean_norm_on_request() -> None:
    # D(o) = 0.5 |o|^2 has grad o: the norm of each interpolate is known in closed form.
    real, fake = torch.ones(2, 8, 2), torch.zeros(2, 8, 2)
    eps = torch.tensor([0.5, 1.0])
    gp, norm = gradient_penalty(lambda o: 0.5 * (o**2).flatten(1).sum(1), real, fake, epsilon=eps, return_norm=True)
    norms = eps * 4.0  # |eps * ones(16)| = 4 eps
    torch.testing.assert_close(norm, norms.mean())
    torch.testing.assert_close(gp, ((norms - 1) ** 2).mean())
    assert not norm.requires_grad


def test_bce_losses_are_social_gans_with_label_noise() -> None:
    real, fake = torch.tensor([2.0, -1.0]), torch.tensor([0.5, -3.0])
    torch.manual_seed(0)
    d = bce_critic_loss(real, fake)
    torch.manual_seed(0)
    u = torch.empty(()).uniform_(0.7, 1.2)
    assert 0.7 <= u <= 1.2

    def bce(x: torch.Tensor, y: float) -> torch.Tensor:  # -y log s(x) - (1 - y) log(1 - s(x)), by hand
        s = torch.sigmoid(x)
        return (-y * torch.log(s) - (1 - y) * torch.log(1 - s)).mean()

    assert d.item() == pytest.approx((bce(real, u.item()) + bce(fake, 0.0)).item(), rel=1e-5)
    torch.manual_seed(1)
    g = bce_generator_loss(fake)
    torch.manual_seed(1)
    assert g.item() == pytest.approx(bce(fake, torch.empty(()).uniform_(0.7, 1.2).item()).item(), rel=1e-5)
    w = torch.tensor([1.0, 0.0])  # weights drop a sample from both terms
    torch.manual_seed(0)
    assert bce_critic_loss(real, fake, w).item() == pytest.approx((bce(real[:1], u.item()) + bce(fake[:1], 0.0)).item(),
                                                                   rel=1e-5)


def _three_samples() -> tuple[torch.Tensor, torch.Tensor]:
    """One actor, samples 0 / (3, 0) / (0, 4) at every point (pairwise 3, 4, 5 m) and noises (0, 0), (1, 0),
    (0, 2) (pairwise 1, 2, sqrt 5)."""
    samples = torch.zeros(1, 3, 8, 2)
    samples[0, 1] = torch.tensor([3.0, 0.0])
    samples[0, 2] = torch.tensor([0.0, 4.0])
    noise = torch.tensor([[[0.0, 0.0], [1.0, 0.0], [0.0, 2.0]]])
    return samples, noise


def test_diversity_loss_is_the_clipped_distance_ratio_by_hand() -> None:
    samples, noise = _three_samples()
    ratios = [3.0 / 1.0, 4.0 / 2.0, 5.0 / math.sqrt(5.0)]  # pairs (0, 1), (0, 2), (1, 2)
    assert diversity_loss(samples, noise).item() == pytest.approx(-sum(ratios) / 3)
    assert diversity_loss(samples, noise, clip=2.1).item() == pytest.approx(-(2.1 + 2.0 + 2.1) / 3)
    samples.requires_grad_(True)
    diversity_loss(samples, noise, clip=2.1).backward()
    # Only the pair under the clip, (0, 2), pushes: d/dx of -(1/3) * mean_t |x_2,t - x_0,t| / 2 on each point
    # is -(1/3) * (1/8) * (1/2) * the unit vector from sample 0 to sample 2 (+y), and the opposite on sample 0;
    # sample 1 is in clipped pairs only: no gradient. Minimising the loss moves the samples apart.
    g = 1.0 / 3 / 8 / 2
    torch.testing.assert_close(samples.grad[0, 2], torch.tensor([0.0, -g]).expand(8, 2))
    torch.testing.assert_close(samples.grad[0, 0], torch.tensor([0.0, g]).expand(8, 2))
    assert samples.grad[0, 1].abs().max().item() == 0.0
    with pytest.raises(ValueError, match="clip"):
        diversity_loss(samples, noise, clip=0.0)


def test_pack_weight_counts_a_pack_when_all_its_rows_count() -> None:
    w = torch.tensor([1.0, 1.0, 1.0, 0.0, 1.0, 1.0, 1.0])
    assert pack_weight(w, 1) is w
    assert pack_weight(w, 2).tolist() == [1.0, 1.0, 0.0, 0.0, 1.0, 1.0, 0.0]
    assert pack_weight(w, 3).tolist() == [1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0]


def _linear_packed_critic(a: torch.Tensor, packing: int):
    """Pack score ``a . (the pack's rows flattened)``, every row carrying its pack's score (rows of an incomplete
    last pack: that of the pack completed with the first rows, as `scgan_zoo.models.packing`)."""
    from scgan_zoo.models.packing import pack, unpack_scores

    def critic(traj: torch.Tensor) -> torch.Tensor:
        return unpack_scores(pack(traj.flatten(1), packing) @ a, traj.shape[0], packing)

    return critic


def test_packed_gradient_penalty_of_a_linear_critic_by_hand() -> None:
    torch.manual_seed(0)
    a = torch.randn(2 * 8 * 2)
    a = a / a.norm() * 3.0  # the pack's gradient norm is 3 everywhere; each row's half of it is not
    real, fake = torch.randn(5, 8, 2), torch.randn(5, 8, 2)
    critic = _linear_packed_critic(a, 2)
    gp, norm = packed_gradient_penalty(critic, real, fake, packing=2, return_norm=True)
    assert gp.item() == pytest.approx((3.0 - 1.0) ** 2, rel=1e-5)
    assert norm.item() == pytest.approx(3.0, rel=1e-5)
    # the unpacked penalty on the same critic takes per-row norms: 2 * ||a's half|| (each row carries the pack's
    # score twice over the pack), not the pack's norm
    unpacked = gradient_penalty(critic, real[:4], fake[:4])
    rows = [2 * a[:16].norm().item(), 2 * a[16:].norm().item()]
    assert unpacked.item() == pytest.approx(((rows[0] - 1) ** 2 + (rows[1] - 1) ** 2) / 2, rel=1e-5)
    # one eps per pack: real 1, fake 0 -> the interpolate is eps itself
    seen = []
    packed_gradient_penalty(lambda o: seen.append(o.detach()) or critic(o), torch.ones(5, 8, 2), torch.zeros(5, 8, 2),
                            packing=2)
    eps = seen[0][:, 0, 0]
    assert eps[0] == eps[1] and eps[2] == eps[3] and eps[1] != eps[2]
    # a pack with an unusable row (weight 0) is left out; no complete pack: 0
    w = torch.tensor([1.0, 0.0, 1.0, 1.0, 1.0])
    assert packed_gradient_penalty(critic, real, fake, w, packing=2).item() == pytest.approx(4.0, rel=1e-5)
    assert packed_gradient_penalty(critic, real[:1], fake[:1], packing=2).item() == 0.0
    # packing 1 is the WGAN-GP penalty itself (the same random draw)
    torch.manual_seed(1)
    one = packed_gradient_penalty(_linear_packed_critic(a[:16], 1), real, fake, packing=1)
    torch.manual_seed(1)
    assert torch.equal(one, gradient_penalty(_linear_packed_critic(a[:16], 1), real, fake))


def test_packed_gradient_penalty_of_the_sc_critic_against_a_naive_loop(make_batch) -> None:
    """The zoo's packed SC critic: per complete pack, (||d D_p / d (its 2 rows)|| - 1)^2 from its own backward
    pass, weighted by the pack's weight; the incomplete pack (row 4) out."""
    from tests.models.test_critics import sc_critic

    torch.manual_seed(0)
    critic = sc_critic(packing=2)
    batch = make_batch(5)
    real, fake = torch.randn(5, 8, 2) * 5, torch.randn(5, 8, 2) * 5
    eps = torch.tensor([0.2, 0.2, 0.7, 0.7, 0.4])
    w = torch.tensor([1.0, 1.0, 1.0, 1.0, 1.0])
    got, got_norm = packed_gradient_penalty(lambda o: critic(batch, o), real, fake, w, eps, return_norm=True, packing=2)
    inter = (eps.view(5, 1, 1) * real + (1 - eps.view(5, 1, 1)) * fake).requires_grad_(True)
    norms = []
    for p in range(2):
        (g,) = torch.autograd.grad(critic(batch, inter)[2 * p], inter)
        assert g[[i for i in range(5) if i // 2 != p]].abs().max() == 0  # other rows do not move pack p's score
        norms.append(torch.linalg.vector_norm(g[2 * p:2 * p + 2]).item())
    assert got.item() == pytest.approx(sum((n - 1) ** 2 for n in norms) / 2, rel=1e-5)
    assert got_norm.item() == pytest.approx(sum(norms) / 2, rel=1e-5)
    w[3] = 0.0  # pack (2, 3) out
    assert packed_gradient_penalty(lambda o: critic(batch, o), real, fake, w, eps, packing=2).item() == pytest.approx(
        (norms[0] - 1) ** 2, rel=1e-5)


@pytest.mark.parametrize("packing", [1, 2])
def test_score_gradient_norm_recovers_the_critic_gradient_from_the_loss_backward(packing: int) -> None:
    torch.manual_seed(0)
    a = torch.randn(packing * 8 * 2)
    fake = torch.randn(5, 8, 2, requires_grad=True)
    scores = _linear_packed_critic(a, packing)(fake)
    scores.retain_grad()
    w = torch.tensor([1.0, 1.0, 1.0, 1.0, 0.0])
    bce_critic_loss(torch.zeros(5), scores, pack_weight(w, packing)).backward()  # a loss not linear in the score
    norms = score_gradient_norm(fake.grad, scores.grad, packing)
    assert norms.shape == (5 // packing,)
    expected = a.norm().item()
    assert norms[: 4 // packing].tolist() == pytest.approx([expected] * (4 // packing), rel=1e-5)
    if packing == 1:
        assert math.isnan(norms[4].item())  # weight 0: the loss did not read that score
