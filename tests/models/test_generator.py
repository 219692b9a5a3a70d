"""TrajectoryGenerator: shapes, one scene encoding per actor for K samples, noise handling."""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch

from scgan_zoo.models.generator import TrajectoryGenerator
from scgan_zoo.schema import FUTURE_STEPS


def tiny_generator(**kwargs) -> TrajectoryGenerator:
    args = dict(backbone="mobilenetv3_small_050", noise_dim=4, history_hidden=(16,), decoder_hidden=(32,))
    args.update(kwargs)
    return TrajectoryGenerator(**args).eval()


def test_shapes_and_attributes(make_batch) -> None:
    gen = tiny_generator()
    batch = make_batch(batch_size=3)
    assert gen.noise_dim == 4 and gen.future_steps == FUTURE_STEPS == 8
    assert gen(batch).shape == (3, 1, FUTURE_STEPS, 2)
    assert gen(batch, num_samples=5).shape == (3, 5, FUTURE_STEPS, 2)
    assert gen.sample(batch, num_samples=2).shape == (3, 2, FUTURE_STEPS, 2)


def test_k_samples_share_one_scene_encoding_and_differ(make_batch) -> None:
    gen = tiny_generator()
    calls: list[tuple[int, ...]] = []
    gen.scene_encoder.register_forward_hook(lambda mod, inp, out: calls.append(tuple(inp[0].shape)))
    batch = make_batch(batch_size=3)
    out = gen(batch, num_samples=6)
    assert calls == [(3, 3, 32, 32)]  # backbone run once, on the B actors (not B * K)
    # Fresh noise per sample: no two samples of an actor coincide.
    d = (out[:, :, None] - out[:, None, :]).abs().amax(dim=(-1, -2))  # [B, K, K]
    off_diag = ~torch.eye(6, dtype=torch.bool)
    assert (d[:, off_diag] > 1e-6).all()


def test_given_noise_per_sample_is_independent_of_the_other_samples(make_batch) -> None:
    gen = tiny_generator()
    batch = make_batch(batch_size=2)
    z = torch.randn(2, 3, gen.noise_dim)
    with torch.no_grad():
        out = gen(batch, noise=z)
        assert out.shape == (2, 3, FUTURE_STEPS, 2)
        for k in range(3):
            torch.testing.assert_close(gen(batch, noise=z[:, k : k + 1])[:, 0], out[:, k])
        torch.testing.assert_close(gen(batch, num_samples=3, noise=z), out)


def test_noise_dim_zero_is_deterministic(make_batch) -> None:
    gen = tiny_generator(noise_dim=0)
    batch = make_batch(batch_size=2)
    with torch.no_grad():
        a, b = gen(batch, num_samples=4), gen(batch, num_samples=4)
    torch.testing.assert_close(a, b)
    torch.testing.assert_close(a, a[:, :1].expand_as(a))


def test_bad_noise_shapes_raise(make_batch) -> None:
    gen = tiny_generator()
    batch = make_batch(batch_size=2)
    with pytest.raises(ValueError, match="noise"):
        gen(batch, noise=torch.randn(2, gen.noise_dim))
    with pytest.raises(ValueError, match="noise_dim"):
        gen(batch, noise=torch.randn(2, 3, gen.noise_dim + 1))
    with pytest.raises(ValueError, match="num_samples"):
        gen(batch, num_samples=2, noise=torch.randn(2, 3, gen.noise_dim))
    with pytest.raises(ValueError, match="num_samples"):
        gen(batch, num_samples=0)


def test_invalid_history_steps_are_ignored_valid_ones_are_not(make_batch) -> None:
    gen = tiny_generator()
    batch = make_batch(batch_size=2)
    batch.history_valid[:, 0] = False
    z = torch.randn(2, 1, gen.noise_dim)
    with torch.no_grad():
        ref = gen(batch, noise=z)
        junk = replace(batch, history=batch.history.clone())
        junk.history[:, 0] = 1e3
        torch.testing.assert_close(gen(junk, noise=z), ref)
        moved = replace(batch, history=batch.history.clone())
        moved.history[:, -1, 2] += 5.0  # current speed
        assert not torch.allclose(gen(moved, noise=z), ref)


def test_scene_matters_unless_disabled(make_batch) -> None:
    batch = make_batch(batch_size=2)
    other = replace(batch, raster=torch.rand_like(batch.raster))
    z = torch.randn(2, 1, 4)
    with torch.no_grad():
        gen = tiny_generator()
        assert not torch.allclose(gen(batch, noise=z), gen(other, noise=z))
        blind = tiny_generator(use_scene=False)
        assert blind.scene_encoder is None
        torch.testing.assert_close(blind(batch, noise=z), blind(other, noise=z))


def test_gradients_reach_backbone_and_mlps(make_batch) -> None:
    gen = tiny_generator().train()
    gen(make_batch(batch_size=2), num_samples=2).square().sum().backward()
    params = dict(gen.named_parameters())
    for name in ("decoder.layers.0.weight", "history_encoder.0.weight", "scene_encoder.body.conv_stem.weight"):
        assert params[name].grad is not None and params[name].grad.abs().sum() > 0, name


def test_rejects_negative_noise_dim() -> None:
    with pytest.raises(ValueError, match="noise_dim"):
        tiny_generator(noise_dim=-1)


def _moving_batch(make_batch, speed: float = 8.0):
    batch = make_batch(batch_size=3)
    h = torch.zeros(3, 5, 6)
    h[:, :, 0] = -speed * 0.1 * torch.arange(4, -1, -1)
    h[:, :, 2] = speed
    return replace(batch, history=h, history_valid=torch.ones(3, 5, dtype=torch.bool))


def test_cv_residual_starts_near_constant_velocity_and_absolute_near_the_actor(make_batch) -> None:
    # At initialization a residual generator is within a few metres of the constant-velocity line
    # (8 m/s: 32 m at 4 s), where the paper's absolute output sits within ~0.5 m of the actor.
    torch.manual_seed(0)
    batch = _moving_batch(make_batch)
    t = torch.arange(1, FUTURE_STEPS + 1) * 0.5
    cv = torch.stack((8.0 * t, torch.zeros(FUTURE_STEPS)), -1)
    with torch.no_grad():
        residual = tiny_generator()(batch, num_samples=4)
        absolute = tiny_generator(output="absolute")(batch, num_samples=4)
    assert (residual - cv).norm(dim=-1).amax() < 4.0
    assert absolute.norm(dim=-1).amax() < 1.0
    # The residual is t * r: it grows with the horizon, zero offset at t = 0.
    offsets = (residual - cv).norm(dim=-1).mean(dim=(0, 1))
    assert offsets[-1] > offsets[0]


def test_noise_at_every_layer_spreads_samples_more_than_at_the_input(make_batch) -> None:
    batch = _moving_batch(make_batch)

    def spread(**kw) -> float:
        from scgan_zoo.metrics import sample_spread

        torch.manual_seed(0)
        with torch.no_grad():
            return float(sample_spread(tiny_generator(**kw)(batch, num_samples=20)).mean())

    assert spread(noise_injection="every_layer") > 2 * spread(noise_injection="input", output="absolute")


def test_decoder_layers_take_the_noise_as_configured() -> None:
    every = tiny_generator(noise_dim=4, decoder_hidden=(32, 16))
    first = tiny_generator(noise_dim=4, decoder_hidden=(32, 16), noise_injection="input")
    emb = every.embed_dim
    assert [layer.in_features for layer in every.decoder.layers] == [emb + 4, 32 + 4, 16 + 4]
    assert [layer.in_features for layer in first.decoder.layers] == [emb + 4, 32, 16]
    with pytest.raises(ValueError, match="output"):
        tiny_generator(output="velocity")
