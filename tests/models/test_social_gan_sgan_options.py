"""Social-GAN's options that train as the released SGAN-20VP-20 models (issue 28): global noise, sgan's input
frame, the global critic, the per-window variety loss; each shown on a tiny batch of whole windows."""

from __future__ import annotations

import math

import pytest
import torch

from scgan_zoo.models.social_gan import PoolHiddenNet, SocialGAN, SocialGANCritic, SocialGANGenerator
from scgan_zoo.schema import ETH_UCY_LAYOUT
from scgan_zoo.tasks import losses
from tests.models._social import window_batch

S, T = ETH_UCY_LAYOUT.history_steps, ETH_UCY_LAYOUT.future_steps


def generator(**kw) -> SocialGANGenerator:
    args = {"embedding_dim": 8, "encoder_hidden_dim": 12, "decoder_hidden_dim": 12, "mlp_dim": 16,
            "bottleneck_dim": 8, "pool_mlp_dim": 16, "noise_dim": 4, "time_layout": ETH_UCY_LAYOUT}
    return SocialGANGenerator(**{**args, **kw})


def critic(**kw) -> SocialGANCritic:
    return SocialGANCritic(**{"embedding_dim": 8, "hidden_dim": 12, "mlp_dim": 16, "pool_mlp_dim": 16,
                              "time_layout": ETH_UCY_LAYOUT, **kw})


def world_of(batch, traj: torch.Tensor) -> torch.Tensor:
    """Actor-frame ``traj [B, ..., 2]`` in the world, by hand from ``meta``."""
    out = torch.empty_like(traj)
    for b, m in enumerate(batch.meta):
        c, s = math.cos(m["heading_world"]), math.sin(m["heading_world"])
        x, y = traj[b, ..., 0], traj[b, ..., 1]
        out[b, ..., 0] = m["origin_world"][0] + c * x - s * y
        out[b, ..., 1] = m["origin_world"][1] + s * x + c * y
    return out


# ------------------------------------------------------------------ global noise
def test_window_noise_is_one_draw_per_window_shared_by_its_pedestrians():
    batch, _, _ = window_batch((3, 2, 1))
    gen = generator(noise_mix="window")
    torch.manual_seed(0)
    z = gen.draw_noise(batch, 5, batch.future)
    torch.manual_seed(0)
    expected = torch.randn(3, 5, 4)[torch.tensor([0, 0, 0, 1, 1, 2])]  # windows in order of appearance
    torch.testing.assert_close(z, expected)
    torch.manual_seed(0)
    per_sample = generator().draw_noise(batch, 5, batch.future)  # today's: every pedestrian its own draw
    assert all(not torch.equal(per_sample[i], per_sample[j]) for i in range(6) for j in range(i))
    # forward draws it so: the same futures as with the expected noise given explicitly
    torch.manual_seed(0)
    drawn = gen(batch, num_samples=5)
    torch.testing.assert_close(drawn, gen(batch, noise=expected))


def test_window_noise_needs_windows():
    batch, _, _ = window_batch((2,))
    for m in batch.meta:
        del m["window"]
    with pytest.raises(ValueError, match="window"):
        generator(noise_mix="window")(batch, num_samples=2)
    with pytest.raises(ValueError, match="noise_mix"):
        generator(noise_mix="global")


# ------------------------------------------------------------------ sgan's input frame
def test_sgan_frame_inputs_are_world_axis_step_displacements_computed_by_hand():
    batch, world, members = window_batch((3, 2))
    pos, valid, steps, defined, heading = generator(input_frame="sgan").inputs(batch)
    assert steps.shape == (5, 3, S, 2) and bool(defined[valid[..., 0]].all())
    for b in range(5):
        origin = world[b, S - 1]
        for a, j in enumerate([b, *members[b]]):  # agent 0 the target, then its neighbour rows
            torch.testing.assert_close(pos[b, a], world[j, :S] - origin, atol=1e-5, rtol=0)
            hand = torch.cat((torch.zeros(1, 2), world[j, 1:S] - world[j, : S - 1]))  # sgan's obs_traj_rel
            torch.testing.assert_close(steps[b, a], hand, atol=1e-5, rtol=0)
    assert heading is not None
    # the zoo's frame: actor-frame velocities (m/s) of the S - 1 steps
    pos_a, _, vel_a, _, none = generator().inputs(batch)
    assert none is None and vel_a.shape == (5, 3, S - 1, 2)
    torch.testing.assert_close(vel_a[:, 0], torch.diff(batch.history[..., :2], dim=1) / ETH_UCY_LAYOUT.history_dt)


@pytest.mark.parametrize("pool_every_timestep", [False, True])
def test_sgan_frame_predictions_do_not_depend_on_the_heading_of_the_actor_frame(pool_every_timestep):
    """The same world data in two actor frames (other headings): sgan's frame gives the same world futures,
    the zoo's rotated frame does not."""
    a, _, _ = window_batch((3, 2), headings=torch.zeros(5))
    b, _, _ = window_batch((3, 2), headings=torch.tensor([0.3, -2.0, 1.0, 2.5, -0.7]))
    noise = torch.randn(5, 2, 4)
    for frame, same in (("sgan", True), ("actor", False)):
        torch.manual_seed(0)
        gen = generator(input_frame=frame, pool_every_timestep=pool_every_timestep)
        wa, wb = world_of(a, gen(a, noise=noise)), world_of(b, gen(b, noise=noise))
        assert torch.allclose(wa, wb, atol=1e-4) == same, frame
        torch.manual_seed(0)
        disc = critic(input_frame=frame)
        assert torch.allclose(disc(a, a.future), disc(b, b.future), atol=1e-5) == same, frame


# ------------------------------------------------------------------ the global critic
def test_pool_groups_is_the_per_group_pooling_of_forward():
    torch.manual_seed(0)
    net = PoolHiddenNet(embedding_dim=4, hidden_dim=3, mlp_dim=8, bottleneck_dim=5)
    hidden, pos, angle = torch.randn(6, 3), torch.randn(6, 2), torch.randn(6)
    groups = torch.tensor([7, 2, 7, 7, 2, 9])
    out = net.pool_groups(hidden, pos, groups)
    turned = net.pool_groups(hidden, pos, groups, angle=angle)
    for g in (7, 2, 9):
        rows = (groups == g).nonzero().squeeze(1)
        ref = net(hidden[None, rows], pos[None, rows], torch.ones(1, len(rows), dtype=torch.bool))[0]
        torch.testing.assert_close(out[rows], ref)
        for i in rows.tolist():  # each query's relative positions turned into its own frame
            c, s = math.cos(float(angle[i])), math.sin(float(angle[i]))
            rel = pos[rows] - pos[i]
            rel = torch.stack((c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1]), dim=-1)
            hand = net.mlp(torch.cat((net.spatial_embedding(rel), hidden[rows]), dim=-1)).amax(0)
            torch.testing.assert_close(turned[i], hand)


@pytest.mark.parametrize("frame", ["actor", "sgan"])
def test_global_critic_scores_depend_on_the_other_pedestrians_futures_of_the_window(frame):
    batch, _, _ = window_batch((3, 2))
    torch.manual_seed(0)
    glob, loc = critic(pooling="global", input_frame=frame), critic(input_frame=frame)
    moved = batch.future.clone()
    moved[1] += torch.linspace(0, 2, T)[:, None]  # pedestrian 1 (window 0) walks elsewhere
    for disc, changed in ((glob, [0, 1, 2]), (loc, [1])):
        before, after = disc(batch, batch.future), disc(batch, moved)
        differ = [i for i in range(5) if not torch.isclose(before[i], after[i], atol=1e-6)]
        assert differ == changed
    # pedestrians alone in their windows: the global critic scores each from its own trajectory only
    alone, _, _ = window_batch((1, 1, 1))
    other = alone.future.clone()
    other[1] += 1.0
    s0, s1 = glob(alone, alone.future), glob(alone, other)
    assert torch.equal(s0[[0, 2]], s1[[0, 2]]) and not torch.equal(s0[1], s1[1])


def test_global_critic_is_twice_differentiable_for_the_gradient_penalty():
    batch, _, _ = window_batch((3, 2))
    disc = critic(pooling="global")
    traj = batch.future.clone().requires_grad_(True)
    (grad,) = torch.autograd.grad(disc(batch, traj).sum(), traj, create_graph=True)
    penalty = ((grad.flatten(1).norm(dim=1) - 1) ** 2).mean()
    penalty.backward()
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in disc.pool_net.parameters())


def test_social_gan_passes_the_options_to_both_networks():
    gan = SocialGAN(noise_mix="window", critic_pooling="global", input_frame="sgan", pool_mlp_dim=16,
                    time_layout=ETH_UCY_LAYOUT)
    assert (gan.generator.noise_mix, gan.generator.input_frame) == ("window", "sgan")
    assert (gan.critic.pooling, gan.critic.input_frame) == ("global", "sgan")
    assert gan.critic.pool_net.mlp[0].out_features == 16
    default = SocialGAN()
    assert (default.generator.noise_mix, default.generator.input_frame, default.critic.pooling) == (
        "sample", "actor", "local")
    assert not hasattr(default.critic, "pool_net")
    with pytest.raises(ValueError, match="pooling"):
        SocialGAN(critic_pooling="pooled")
    with pytest.raises(ValueError, match="input_frame"):
        SocialGAN(input_frame="world")


# ------------------------------------------------------------------ variety loss per window
def test_window_variety_loss_is_sgans_per_window_minimum_summed_over_windows():
    torch.manual_seed(0)
    samples, target = torch.randn(5, 4, T, 2), torch.randn(5, T, 2)
    valid = torch.ones(5, T, dtype=torch.bool)
    valid[3, 7:] = False
    windows = torch.tensor([4, 4, 4, 1, 1])
    loss, best = losses.sgan_window_variety_loss(samples, target, valid, windows)
    expected = 0.0
    for w in (4, 1):
        rows = (windows == w).nonzero().squeeze(1).tolist()
        per_k, count = [], 0
        for k in range(4):
            total = 0.0
            for i in rows:
                prev_p, prev_q = torch.zeros(2), torch.zeros(2)
                for t in range(T):
                    if valid[i, t] and (t == 0 or valid[i, t - 1]):
                        d = (samples[i, k, t] - prev_p) - (target[i, t] - prev_q)
                        total += float((d ** 2).sum())
                        count += k == 0
                    prev_p, prev_q = samples[i, k, t], target[i, t]
            per_k.append(total)
        expected += min(per_k) / count
        assert all(int(best[i]) == per_k.index(min(per_k)) for i in rows)
    assert math.isclose(float(loss), expected, rel_tol=1e-5)
    # one pedestrian per window: sgan's per-pedestrian form
    single, _ = losses.sgan_window_variety_loss(samples, target, valid, torch.arange(5))
    torch.testing.assert_close(single, losses.sgan_variety_loss(samples, target, valid)[0])
