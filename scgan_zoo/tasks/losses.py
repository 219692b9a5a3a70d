"""Losses of the GAN task (WGAN-GP, Gulrajani et al. 2017; the standard GAN loss and the variety loss as
Social-GAN, Gupta et al. 2018, trains them; PacGAN's per-pack gradient penalty, Lin et al. 2018; DSGAN's
diversity-sensitive term, Yang et al. 2019) as plain functions.

Every function takes an optional per-sample ``weight [B]`` (1 = use the sample, 0 = ignore it) and
averages with `weighted_mean`, so a batch whose samples are partly unusable (e.g. a ground-truth future
with unobserved points) still gives a well-defined loss — and a batch with none gives 0 rather than NaN,
which keeps every DDP rank running the same backward passes.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch
import torch.nn.functional as F
from torch import Tensor

from scgan_zoo.metrics.functional.displacement import pairwise_sample_distances
from scgan_zoo.models.packing import complete_rows


def weighted_mean(values: Tensor, weight: Tensor | None = None) -> Tensor:
    """Mean of ``values [B]`` weighted by ``weight [B]`` (>= 0); 0 when the weights sum to 0."""
    if weight is None:
        return values.mean()
    weight = weight.to(values.dtype)
    return (values * weight).sum() / weight.sum().clamp_min(1.0)


def critic_loss(real_scores: Tensor, fake_scores: Tensor, weight: Tensor | None = None) -> Tensor:
    """Wasserstein critic loss ``E[D(fake)] - E[D(real)]`` (to be minimised by the critic).

    Args:
        real_scores: critic scores ``[B]`` of the ground-truth trajectories.
        fake_scores: critic scores ``[B]`` of generated trajectories of the same scenes.
        weight: optional ``[B]`` sample weights (applied to both terms).
    """
    return weighted_mean(fake_scores, weight) - weighted_mean(real_scores, weight)


def generator_loss(fake_scores: Tensor, weight: Tensor | None = None) -> Tensor:
    """Wasserstein generator loss ``-E[D(fake)]`` for critic scores ``fake_scores [B]``."""
    return -weighted_mean(fake_scores, weight)


def bce_critic_loss(real_scores: Tensor, fake_scores: Tensor, weight: Tensor | None = None) -> Tensor:
    """The standard GAN discriminator loss on logits, as Social-GAN trains it (sgan ``losses.gan_d_loss``):
    binary cross-entropy against a target of ``u ~ U(0.7, 1.2)`` for the real trajectories (one draw per
    batch: label smoothing and noise) and 0 for the generated ones."""
    target = torch.empty((), device=real_scores.device).uniform_(0.7, 1.2).to(real_scores.dtype)
    real = F.binary_cross_entropy_with_logits(real_scores, target.expand_as(real_scores), reduction="none")
    fake = F.binary_cross_entropy_with_logits(fake_scores, torch.zeros_like(fake_scores), reduction="none")
    return weighted_mean(real, weight) + weighted_mean(fake, weight)


def bce_generator_loss(fake_scores: Tensor, weight: Tensor | None = None) -> Tensor:
    """The non-saturating generator loss on logits (sgan ``losses.gan_g_loss``): binary cross-entropy of the
    generated trajectories' scores against ``u ~ U(0.7, 1.2)``."""
    target = torch.empty((), device=fake_scores.device).uniform_(0.7, 1.2).to(fake_scores.dtype)
    return weighted_mean(
        F.binary_cross_entropy_with_logits(fake_scores, target.expand_as(fake_scores), reduction="none"), weight
    )


def gradient_penalty(
    critic: Callable[[Tensor], Tensor],
    real: Tensor,
    fake: Tensor,
    weight: Tensor | None = None,
    epsilon: Tensor | None = None,
    return_norm: bool = False,
) -> Tensor | tuple[Tensor, Tensor]:
    """WGAN-GP penalty ``E[(||grad_o D(o~)||_2 - 1)^2]`` on ``o~ = eps * real + (1 - eps) * fake``.

    The gradient is taken w.r.t. the trajectory coordinates, flattened per sample (``T * 2`` values),
    with ``create_graph=True`` so the penalty can be back-propagated into the critic's parameters.
    The result is *not* multiplied by the penalty weight lambda.

    Args:
        critic: ``traj [B, T, 2] -> scores [B]`` (the scene is bound by the caller); must be
            differentiable twice w.r.t. ``traj``.
        real: ground-truth trajectories ``[B, T, 2]``.
        fake: generated trajectories ``[B, T, 2]`` (detached or not: only the interpolate is differentiated).
        weight: optional ``[B]`` sample weights.
        epsilon: interpolation factors ``[B]`` in [0, 1]; drawn from U[0, 1] per sample when omitted.
        return_norm: also return the (weighted, detached) mean gradient norm, a training diagnostic.
    """
    _check_pair("gradient_penalty", real, fake)
    B = real.shape[0]
    if epsilon is None:
        epsilon = torch.rand(B, device=real.device, dtype=real.dtype)
    interpolate = _interpolate(real, fake, epsilon)
    with torch.enable_grad():
        scores = critic(interpolate)
        (grad,) = torch.autograd.grad(scores.sum(), interpolate, create_graph=True)
    norm = torch.linalg.vector_norm(grad.reshape(B, -1), ord=2, dim=1)
    return _penalty(norm, weight, return_norm)


def _check_pair(name: str, real: Tensor, fake: Tensor) -> None:
    if real.shape != fake.shape:
        raise ValueError(f"{name}: real {tuple(real.shape)} and fake {tuple(fake.shape)} differ")


def _interpolate(real: Tensor, fake: Tensor, epsilon: Tensor) -> Tensor:
    """``eps * real + (1 - eps) * fake`` per row (``epsilon [B]``), detached from both, a leaf requiring grad."""
    eps = epsilon.to(real.dtype).view(real.shape[0], *([1] * (real.dim() - 1)))
    return (eps * real.detach() + (1.0 - eps) * fake.detach()).requires_grad_(True)


def _penalty(norm: Tensor, weight: Tensor | None, return_norm: bool) -> Tensor | tuple[Tensor, Tensor]:
    """``E_w[(norm - 1)^2]`` over the gradient norms ``[N]``, and their detached weighted mean if asked."""
    penalty = weighted_mean((norm - 1.0) ** 2, weight)
    if return_norm:
        return penalty, weighted_mean(norm.detach(), weight)
    return penalty


def pack_weight(weight: Tensor, packing: int) -> Tensor:
    """Per row, the smallest weight of its pack (`scgan_zoo.models.packing`: rows ``p*m .. p*m + m - 1``), 0 in
    an incomplete last pack: a pack counts only when all its members do. ``weight [B]`` -> ``[B]``.

    >>> pack_weight(torch.tensor([1.0, 0.0, 1.0, 1.0, 1.0]), 2)
    tensor([0., 0., 1., 1., 0.])
    """
    if packing == 1:
        return weight
    B = weight.shape[0]
    full = (B // packing) * packing
    per_pack = weight[:full].reshape(-1, packing).amin(dim=1).repeat_interleave(packing)
    return torch.cat((per_pack, torch.zeros_like(weight[full:])))


def _pack_rows(values: Tensor, packing: int) -> Tensor:
    """``[B, ...]`` -> the complete packs' rows flattened per pack, ``[B // packing, packing * ...]``."""
    full = (values.shape[0] // packing) * packing
    return values[:full].reshape(full // packing, packing * math.prod(values.shape[1:]))


def packed_gradient_penalty(
    critic: Callable[[Tensor], Tensor],
    real: Tensor,
    fake: Tensor,
    weight: Tensor | None = None,
    epsilon: Tensor | None = None,
    return_norm: bool = False,
    *,
    packing: int,
) -> Tensor | tuple[Tensor, Tensor]:
    """PacGAN's WGAN-GP penalty for a packed critic (`scgan_zoo.models.packing`: every row carries the score of its
    pack of ``packing`` consecutive rows): per pack ``p``, ``(||grad D_p(o~_p)||_2 - 1)^2`` with one ``eps`` per
    pack, the gradient w.r.t. all ``packing * T * 2`` coordinates of the pack, and the pack's weight the smallest
    of its rows' (`pack_weight`); an incomplete last pack is left out. Arguments and result as
    `gradient_penalty` (``epsilon [B]`` then holds each pack's value on its rows); ``packing = 1`` is exactly
    `gradient_penalty`.
    """
    if packing == 1:
        return gradient_penalty(critic, real, fake, weight, epsilon, return_norm)
    _check_pair("packed_gradient_penalty", real, fake)
    B = real.shape[0]
    if epsilon is None:
        epsilon = torch.rand(-(-B // packing), device=real.device, dtype=real.dtype).repeat_interleave(packing)[:B]
    interpolate = _interpolate(real, fake, epsilon)
    with torch.enable_grad():
        # each complete pack's score once (its m rows all carry it), the incomplete pack's not at all
        scores = critic(interpolate) * complete_rows(B, packing, real.device).to(real.dtype) / packing
        (grad,) = torch.autograd.grad(scores.sum(), interpolate, create_graph=True)
    norm = torch.linalg.vector_norm(_pack_rows(grad, packing), ord=2, dim=1)  # [B // packing]
    weight = torch.ones(B, device=real.device, dtype=real.dtype) if weight is None else weight
    weight = _pack_rows(pack_weight(weight, packing), packing)[:, 0]
    return _penalty(norm, weight, return_norm)


def score_gradient_norm(traj_grad: Tensor, score_grad: Tensor, packing: int = 1) -> Tensor:
    """Per row ``||dD/d traj||_2``, recovered from the backward pass of a loss ``L = sum_r l_r(D_r)``.

    ``traj_grad [B, T, 2]`` is ``dL/d traj`` (through the critic only) and ``score_grad [B]`` is ``dL/dD_r``; for a
    row scored alone ``dL/d traj_r = (dL/dD_r) dD_r/d traj_r``, so the norm is ``||traj_grad_r|| / |score_grad_r|``.
    With ``packing = m`` the rows of a pack share the score ``D_p``, ``dL/d traj_r = (sum_{r' in p} dL/dD_r')
    dD_p/d traj_r``, and the norm is the pack's, over its ``m * T * 2`` coordinates. Returns the norms ``[P]`` of
    the complete packs (``P = B`` without packing); NaN where the loss did not depend on the score (weight 0).

    >>> traj_grad = torch.tensor([[[0.3, 0.4]], [[0.0, 0.0]]])  # dL/d traj = -0.1 * dD/d traj, weight 0 for row 1
    >>> score_gradient_norm(traj_grad, torch.tensor([-0.1, 0.0]))
    tensor([5., nan])
    """
    g = _pack_rows(score_grad, packing).sum(dim=1)
    norm = torch.linalg.vector_norm(_pack_rows(traj_grad, packing), ord=2, dim=1)
    return torch.where(g != 0, norm / g.abs().clamp_min(torch.finfo(g.dtype).tiny), torch.nan)


def diversity_loss(samples: Tensor, noise: Tensor, clip: float | None = None) -> Tensor:
    """DSGAN's diversity-sensitive term (Yang et al. 2019, eq. 2) as a loss to be minimised by the generator:

    ``-mean_{actors, pairs i < j} min(d_x(i, j) / d_z(i, j), clip)``

    with ``d_x`` the mean over the T points of the distance between two samples of the same actor (metres) and
    ``d_z`` their noises' Euclidean distance (`pairwise_sample_distances`). Maximising the ratio makes the samples
    move with z; the clip (``tau``, metres per unit of noise distance; None = no clip) stops the push once they
    do, so the term cannot pull the samples apart beyond what the adversarial term accepts. Its weight (DSGAN's
    lambda) is the caller's.

    Args:
        samples: ``[B, K, T, 2]``, K >= 2 samples per actor; gradients flow into every one.
        noise: ``[B, K, Z]`` their noise.
        clip: ``tau`` > 0, or None.

    >>> samples = torch.zeros(1, 2, 8, 2)
    >>> samples[0, 1] = torch.tensor([3.0, 4.0])  # 5 m apart at every point
    >>> noise = torch.tensor([[[0.0, 0.0], [2.0, 0.0]]])  # noises 2 apart
    >>> diversity_loss(samples, noise), diversity_loss(samples, noise, clip=1.0)
    (tensor(-2.5000), tensor(-1.))
    """
    if clip is not None and not clip > 0:
        raise ValueError(f"diversity_loss: clip must be > 0 or None, got {clip}")
    d_x, d_z = pairwise_sample_distances(samples, noise)
    ratio = d_x / d_z.clamp_min(torch.finfo(d_x.dtype).eps)
    if clip is not None:
        ratio = ratio.clamp_max(clip)
    return -ratio.mean()


def displacement_error(pred: Tensor, target: Tensor, valid: Tensor) -> Tensor:
    """Mean Euclidean distance over the valid points.

    Args:
        pred: ``[..., T, 2]``.
        target: ``[..., T, 2]``, broadcastable to ``pred``; unobserved points may hold anything (even NaN).
        valid: bool ``[..., T]``, broadcastable.

    Returns ``[...]``; entries without any valid point are 0.
    """
    target = torch.where(valid[..., None], target, torch.zeros_like(target))
    dist = torch.linalg.vector_norm(pred - target, ord=2, dim=-1)
    weight = valid.to(pred.dtype)
    return (dist * weight).sum(-1) / weight.sum(-1).clamp_min(1.0)


def step_displacement_error(pred: Tensor, target: Tensor, valid: Tensor) -> Tensor:
    """Mean over the valid steps of the squared error of the step displacements (m^2).

    The step displacements are ``p_t - p_{t-1}`` with ``p_0`` the actor at t_c, the origin of the actor
    frame (Social-GAN's "rel" trajectories); a step is valid when both of its points are (``p_0`` always).

    Args:
        pred: ``[..., T, 2]``.
        target: ``[..., T, 2]``, broadcastable to ``pred``; unobserved points may hold anything (even NaN).
        valid: bool ``[..., T]``, broadcastable.

    Returns ``[...]``: ``sum_t |d_pred_t - d_target_t|^2 / (valid steps)``; 0 without a valid step.
    """
    target = torch.where(valid[..., None], target, torch.zeros_like(target))

    def steps(x: Tensor) -> Tensor:
        return torch.diff(x, dim=-2, prepend=torch.zeros_like(x[..., :1, :]))

    step_valid = valid & torch.cat((torch.ones_like(valid[..., :1]), valid[..., :-1]), dim=-1)
    sq = ((steps(pred) - steps(target)) ** 2).sum(-1)
    weight = step_valid.to(pred.dtype)
    return (sq * weight).sum(-1) / weight.sum(-1).clamp_min(1.0)


def sgan_variety_loss(samples: Tensor, target: Tensor, valid: Tensor) -> tuple[Tensor, Tensor]:
    """Social-GAN's best-of-K loss (sgan ``train.py``, ``l2_loss(..., mode='raw')``): per actor, the lowest
    `step_displacement_error` over the K samples, **summed** over the actors of the batch.

    sgan takes the minimum per window (summed over its pedestrians) and sums those minima over the 64
    windows of its batch; here each actor is its own window (the zoo's batches are actors), so the loss is a
    sum over actors as well, and its weight against the batch-averaged adversarial loss is sgan's.

    Args / returns: as `variety_loss` (``(loss, best [B])``; actors without a valid point count 0).
    """
    if samples.dim() != 4 or samples.shape[0] != target.shape[0] or samples.shape[2:] != target.shape[1:]:
        raise ValueError(
            f"sgan_variety_loss: samples must be [B, K, T, 2] matching target {tuple(target.shape)}, got {tuple(samples.shape)}"
        )
    errors = step_displacement_error(samples, target[:, None], valid[:, None])  # [B, K]
    best_error, best = errors.min(dim=1)
    return (best_error * valid.any(dim=-1).to(best_error.dtype)).sum(), best


def sgan_window_variety_loss(samples: Tensor, target: Tensor, valid: Tensor, windows: Tensor) -> tuple[Tensor, Tensor]:
    """Social-GAN's best-of-K loss per window, as sgan ``train.py`` computes it on its batches of windows: per
    window, the lowest over the K samples of the squared step-displacement error summed over its actors' valid
    steps and divided by their number (``min_k sum / (actors x steps)``), **summed** over the windows.

    Args: as `variety_loss`, plus ``windows [B]`` int (the actors of one window share one, `Batch.window_index`);
    a window's sample ``k`` is a joint one of its actors (one noise draw, ``noise_mix="window"``).
    Returns ``(loss, best [B])``: the sum, and each actor's window's best sample.
    """
    if samples.dim() != 4 or samples.shape[0] != target.shape[0] or samples.shape[2:] != target.shape[1:]:
        raise ValueError(f"sgan_window_variety_loss: samples must be [B, K, T, 2] matching target "
                         f"{tuple(target.shape)}, got {tuple(samples.shape)}")
    if windows.shape != samples.shape[:1]:
        raise ValueError(f"sgan_window_variety_loss: windows must be [B={samples.shape[0]}], got {tuple(windows.shape)}")
    target = torch.where(valid[..., None], target, torch.zeros_like(target))

    def steps(x: Tensor) -> Tensor:
        return torch.diff(x, dim=-2, prepend=torch.zeros_like(x[..., :1, :]))

    step_valid = valid & torch.cat((torch.ones_like(valid[..., :1]), valid[..., :-1]), dim=-1)  # [B, T]
    sq = (((steps(samples) - steps(target)[:, None]) ** 2).sum(-1) * step_valid[:, None].to(samples.dtype)).sum(-1)
    _, group = torch.unique(windows, return_inverse=True)
    W = int(group.max()) + 1 if len(group) else 0
    sums = sq.new_zeros(W, sq.shape[1]).index_add(0, group, sq)  # [W, K]
    n = sq.new_zeros(W).index_add(0, group, step_valid.sum(-1).to(sq.dtype))
    best_sum, best = sums.min(dim=1)
    return (best_sum / n.clamp_min(1.0)).sum(), best[group]


def variety_loss(samples: Tensor, target: Tensor, valid: Tensor) -> tuple[Tensor, Tensor]:
    """Best-of-K (variety) loss: per actor, the lowest mean displacement error over the K samples.

    Args:
        samples: generated trajectories ``[B, K, T, 2]``.
        target: ground-truth future ``[B, T, 2]``.
        valid: observed flags of the target points ``[B, T]`` (invalid points are ignored; an actor with
            no valid point is left out of the mean).

    Returns:
        ``(loss, best)``: the mean over actors of the minimum error (a scalar; gradients flow only
        into each actor's best sample) and the index of that sample ``[B]`` (long).
    """
    if samples.dim() != 4 or samples.shape[0] != target.shape[0] or samples.shape[2:] != target.shape[1:]:
        raise ValueError(
            f"variety_loss: samples must be [B, K, T, 2] matching target {tuple(target.shape)}, got {tuple(samples.shape)}"
        )
    errors = displacement_error(samples, target[:, None], valid[:, None])  # [B, K]
    best_error, best = errors.min(dim=1)
    return weighted_mean(best_error, valid.any(dim=-1)), best


VARIETY_LOSSES: dict[str, Callable[..., tuple[Tensor, Tensor]]] = {
    "ade": variety_loss, "sgan": sgan_variety_loss, "sgan_window": sgan_window_variety_loss,
}
"""The variety losses by the name a task's ``variety_loss_form`` gives (``sgan_window`` also takes ``windows``)."""
