"""GAN zoo entries: registration, defaults per name, shapes, and the CLI-facing constructors."""

from __future__ import annotations

import pytest
import torch

from scgan_zoo.geometry import RasterGeometry
from scgan_zoo.models import create_model, list_models
from scgan_zoo.models.critics import SceneCompliantCritic, TrajectoryCritic
from scgan_zoo.models.gan import SCGAN, BaselineGAN, GANModel
from scgan_zoo.models.generator import TrajectoryGenerator
from tests.conftest import TINY_RASTER

GAN_NAMES = {
    "scgan", "scgan_1channel", "scgan_mnet", "scgan_no_scene",
    "gan_no_scene", "gan_concat_scene", "gan_lstm_no_scene", "gan_lstm_concat_scene",
}

TINY_GENERATOR = dict(
    noise_dim=4, backbone="mobilenetv3_small_050", generator_history_hidden=(16,), generator_decoder_hidden=(32,)
)
TINY_SCGAN = dict(
    TINY_GENERATOR,
    height=TINY_RASTER.height, width=TINY_RASTER.width, resolution=TINY_RASTER.resolution, origin=TINY_RASTER.origin,
    critic_backbone="mobilenetv3_small_050", critic_base_channels=4, critic_num_blocks=3, critic_state_channels=4,
)
TINY_BASELINE = dict(
    TINY_GENERATOR,
    height=TINY_RASTER.height, width=TINY_RASTER.width, resolution=TINY_RASTER.resolution, origin=TINY_RASTER.origin,
    critic_hidden=(16,), critic_lstm_hidden=8, critic_head_hidden=(8,), critic_scene_base_channels=4,
    critic_scene_num_blocks=3,
)


def tiny_kwargs(name: str) -> dict:
    return TINY_SCGAN if name.startswith("scgan") else TINY_BASELINE


def test_all_gan_names_are_registered() -> None:
    assert set(list_models("gan*") + list_models("scgan*")) == GAN_NAMES


@pytest.mark.parametrize("name", list_models("gan*") + list_models("scgan*"))
def test_every_entry_generates_and_scores(name: str, make_batch) -> None:
    torch.manual_seed(0)
    model = create_model(name, **tiny_kwargs(name))
    assert isinstance(model, GANModel)
    assert isinstance(model.generator, TrajectoryGenerator)
    batch = make_batch(batch_size=2)
    samples = model(batch, num_samples=3)
    assert samples.shape == (2, 3, 8, 2)
    assert model.sample(batch, num_samples=2).shape == (2, 2, 8, 2)
    assert model.noise_dim == 4 and model.future_steps == 8
    scores = model.critic(batch, samples[:, 0])
    assert scores.shape == (2,) and torch.isfinite(scores).all()
    # Generator gradients flow through the critic (the adversarial loss of the generator).
    model.critic(batch, samples[:, 1]).sum().backward()
    head = model.generator.decoder.layers[-1].weight
    assert head.grad is not None and head.grad.abs().sum() > 0


@pytest.mark.parametrize(
    ("name", "occupancy", "use_scene", "encoder"),
    [
        ("scgan", "per_step", True, "dcgan"),
        ("scgan_1channel", "max", True, "dcgan"),
        ("scgan_mnet", "per_step", True, "mobilenet"),
        ("scgan_no_scene", "per_step", False, "dcgan"),
    ],
)
def test_scgan_entries_configure_their_critic(name: str, occupancy: str, use_scene: bool, encoder: str) -> None:
    critic = create_model(name, **TINY_SCGAN).critic
    assert isinstance(critic, SceneCompliantCritic)
    assert (critic.occupancy, critic.use_scene, critic.encoder_type) == (occupancy, use_scene, encoder)
    assert critic.geometry == TINY_RASTER
    assert critic.in_chans == (3 if use_scene else 0) + (8 if occupancy == "per_step" else 1)


@pytest.mark.parametrize(
    ("name", "encoder", "use_scene"),
    [
        ("gan_no_scene", "mlp", False),
        ("gan_concat_scene", "mlp", True),
        ("gan_lstm_no_scene", "lstm", False),
        ("gan_lstm_concat_scene", "lstm", True),
    ],
)
def test_baseline_entries_configure_their_critic(name: str, encoder: str, use_scene: bool) -> None:
    model = create_model(name, **TINY_BASELINE)
    assert isinstance(model, BaselineGAN) and model.critic_type == name.removeprefix("gan_")
    critic = model.critic
    assert isinstance(critic, TrajectoryCritic)
    assert (critic.trajectory_encoder, critic.use_scene) == (encoder, use_scene)
    assert (critic.scene_net is not None) == use_scene


def test_kwargs_override_entry_defaults() -> None:
    model = create_model("scgan_1channel", **dict(TINY_SCGAN, critic_occupancy="per_step", sigma=3.0))
    assert model.critic.occupancy == "per_step" and model.critic.rasterizer.sigma == 3.0


def test_scgan_defaults_are_the_papers() -> None:
    model = create_model("scgan")
    assert model.geometry == RasterGeometry(300, 300, 0.2, (50, 150))
    assert model.critic.geometry == model.geometry and model.critic.rasterizer.sigma == 2.0
    assert model.generator.scene_encoder.name == "mobilenetv2_100"
    assert create_model("gan_no_scene").generator.scene_encoder.name == "mobilenetv2_100"


def test_all_entries_share_the_same_generator_architecture() -> None:
    def layout(m: GANModel) -> list[tuple[str, tuple[int, ...]]]:
        return [(n, tuple(p.shape)) for n, p in m.generator.named_parameters()]

    ref = layout(create_model("scgan", **TINY_SCGAN))
    for name in GAN_NAMES - {"scgan"}:
        assert layout(create_model(name, **tiny_kwargs(name))) == ref, name


def test_baseline_rejects_unknown_critic_type() -> None:
    with pytest.raises(ValueError, match="critic_type"):
        BaselineGAN(critic_type="transformer", **TINY_GENERATOR)  # type: ignore[arg-type]


def test_constructors_are_cli_friendly() -> None:
    """jsonargparse (what LightningCLI uses) sees every argument and builds the same model."""
    from jsonargparse import ArgumentParser

    for cls, tiny in ((SCGAN, TINY_SCGAN), (BaselineGAN, TINY_BASELINE)):
        parser = ArgumentParser()
        parser.add_class_arguments(cls, "model")
        cfg = parser.parse_object({"model": {k: list(v) if isinstance(v, tuple) else v for k, v in tiny.items()}})
        model = parser.instantiate_classes(cfg).model
        assert isinstance(model, cls)
        torch.manual_seed(0)
        a = sum(p.numel() for p in model.parameters())
        b = sum(p.numel() for p in cls(**tiny).parameters())
        assert a == b


@pytest.mark.parametrize("name", sorted(GAN_NAMES))
def test_models_read_the_loaders_uint8_raster_as_its_float_twin(name: str) -> None:
    """A batch straight from the loader (uint8 raster) gives what its `Batch.to_float` twin gives, in the
    generator and in the critic: the models convert the raster themselves (0..255 -> 0..1)."""
    import dataclasses

    from tests.conftest import random_batch

    torch.manual_seed(0)
    net = create_model(name, **tiny_kwargs(name)).eval()
    loader_batch = random_batch(2)
    loader_batch = dataclasses.replace(loader_batch, raster=(loader_batch.raster * 255).round().to(torch.uint8))
    float_batch = loader_batch.to_float()
    assert float_batch.raster.dtype == torch.float32 and float_batch.raster.max() <= 1
    noise = torch.randn(2, 3, net.generator.noise_dim)
    with torch.no_grad():
        a = net.generator(loader_batch, num_samples=3, noise=noise)
        b = net.generator(float_batch, num_samples=3, noise=noise)
        torch.testing.assert_close(a, b, rtol=0, atol=0)
        traj = a[:, 0]
        torch.testing.assert_close(net.critic(loader_batch, traj), net.critic(float_batch, traj), rtol=0, atol=0)


@pytest.mark.parametrize("name", ["scgan", "scgan_mnet", "gan_concat_scene", "gan_lstm_no_scene"])
def test_critic_packing_is_a_model_argument_off_by_default(name: str, make_batch) -> None:
    torch.manual_seed(0)
    plain = create_model(name, **tiny_kwargs(name))
    assert plain.critic_packing == plain.critic.packing == 1  # the paper's: each row scored alone
    torch.manual_seed(0)
    same = create_model(name, **tiny_kwargs(name), critic_packing=1)
    assert all(torch.equal(a, b) for a, b in zip(plain.state_dict().values(), same.state_dict().values(), strict=True))
    model = create_model(name, **tiny_kwargs(name), critic_packing=3)
    assert model.critic_packing == model.critic.packing == 3
    scores = model.critic(make_batch(6), torch.zeros(6, model.future_steps, 2))
    assert scores.shape == (6,) and scores[0] == scores[2] and scores[3] == scores[5]
