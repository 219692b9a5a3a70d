"""``configs/models/<name>.yaml``: one per registered model, the registered architecture, and a tiny fit.

Every config is parsed through the real CLI (`scgan_zoo.cli.cli_main(..., run=False)`); the fit test
shrinks the model with command-line overrides and points the data at one tiny synthetic dataset
written once per session, then runs ``trainer.fit`` for 2 generator steps and ``trainer.validate``.
"""

from __future__ import annotations

import inspect
from pathlib import Path
from typing import Any

import pytest
import torch
import yaml

from scgan_zoo.cli import cli_main
from scgan_zoo.data.build import SynthDatasetConfig, write_synthetic_dataset
from scgan_zoo.metrics import paper_metrics
from scgan_zoo.models import create_model, list_models
from tests.conftest import TINY_FIELD, TINY_RASTER

pytestmark = pytest.mark.filterwarnings("ignore:LightningCLI's args parameter")

REPO = Path(__file__).resolve().parents[1]
MODEL_CONFIGS = REPO / "configs" / "models"
DATA_CONFIGS = sorted((REPO / "configs" / "data").glob("*.yaml"))

TINY_GENERATOR = dict(noise_dim=4, backbone="mobilenetv3_small_050", generator_history_hidden=[16],
                      generator_decoder_hidden=[32])
# Tiny constructor arguments per model class (the architecture choice of each entry stays the config's).
TINY_MODEL_ARGS: dict[str, dict[str, Any]] = {
    "SCGAN": dict(TINY_GENERATOR, height=TINY_RASTER.height, width=TINY_RASTER.width,
                  resolution=TINY_RASTER.resolution, origin=list(TINY_RASTER.origin),
                  critic_backbone="mobilenetv3_small_050", critic_base_channels=4, critic_num_blocks=3,
                  critic_state_channels=4),
    "BaselineGAN": dict(TINY_GENERATOR, height=TINY_RASTER.height, width=TINY_RASTER.width,
                        resolution=TINY_RASTER.resolution, origin=list(TINY_RASTER.origin), critic_hidden=[16], critic_lstm_hidden=8, critic_head_hidden=[8],
                        critic_scene_base_channels=4, critic_scene_num_blocks=3),
    "SocialGAN": dict(noise_dim=4, pool_mlp_dim=16, encoder_hidden_dim=8, decoder_hidden_dim=8, mlp_dim=16,
                      critic_hidden_dim=8, critic_mlp_dim=8),
    "SocialLSTM": dict(embedding_dim=8, hidden_dim=12, grid_size=4, neighborhood_size=16.0),
    "ConstantVelocity": {},
}
UNTRAINED = {"constant_velocity", "linear_fit"}  # evaluated only (ForecastEvaluation): no optimizer, nothing to fit
# Configs that train a registered model with other task settings: config name -> registered model.
TRAINING_VARIANTS = {"scgan_l2": "scgan", "social_lstm_eth_ucy": "social_lstm"}
CONFIG_NAMES = sorted([*list_models(), *TRAINING_VARIANTS])
TINY_WORLD = {"num_vehicles": [3, 5], "num_pedestrians": [0, 1], "num_cyclists": [0, 0], "num_steps": 70}


def config_path(name: str) -> Path:
    return MODEL_CONFIGS / f"{name}.yaml"


def load_yaml(path: Path) -> dict[str, Any]:
    return yaml.safe_load(path.read_text())


def model_section(cfg: dict[str, Any]) -> dict[str, Any]:
    """The ``model.init_args.model`` block (class_path + init_args of the zoo model)."""
    return cfg["model"]["init_args"]["model"]


def parse(args: list[str]):
    """The LightningCLI object of ``args`` (nothing run)."""
    return cli_main(args, run=False)


def yaml_value(value: Any) -> str:
    """``value`` as a one-line YAML command-line value."""
    return yaml.safe_dump(value, default_flow_style=True).removesuffix("...\n").strip()


def shapes(module: torch.nn.Module) -> dict[str, tuple[int, ...]]:
    return {k: tuple(v.shape) for k, v in module.state_dict().items()}


def isolated(tmp_path: Path) -> list[str]:
    """Overrides that keep a run's files inside ``tmp_path`` (no logger, no configured callbacks)."""
    return ["--trainer.logger", "false", "--trainer.callbacks", "[]", "--trainer.default_root_dir", str(tmp_path),
            "--trainer.strategy", "auto", "--trainer.accelerator", "cpu", "--trainer.enable_progress_bar", "false",
            "--trainer.enable_model_summary", "false"]


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory) -> Path:
    """A 3-scene synthetic dataset (one scene per split) on the 32 x 32 / 2 m test raster."""
    out = tmp_path_factory.mktemp("configs_data")
    write_synthetic_dataset(out, SynthDatasetConfig(
        scenes=3, seed=1, val_fraction=0.2, test_fraction=0.2, scenes_per_shard=1, time_stride=10,
        raster_height=TINY_RASTER.height, raster_width=TINY_RASTER.width, raster_resolution=TINY_RASTER.resolution,
        raster_origin=TINY_RASTER.origin, field_height=TINY_FIELD.height, field_width=TINY_FIELD.width,
        field_resolution=TINY_FIELD.resolution, field_origin=TINY_FIELD.origin, max_neighbors=4, world=TINY_WORLD,
    ))
    return out


# ---------------------------------------------------------------------- registry <-> configs
def test_every_registered_model_has_a_config() -> None:
    missing = [n for n in list_models() if not config_path(n).is_file()]
    assert not missing, f"registered models without configs/models/<name>.yaml: {missing}"


def test_every_model_config_names_a_registered_model() -> None:
    names = sorted(p.stem for p in MODEL_CONFIGS.glob("*.yaml"))
    assert names == CONFIG_NAMES
    assert all(TRAINING_VARIANTS.get(n, n) in list_models() for n in names)


@pytest.mark.parametrize("name", CONFIG_NAMES)
def test_config_builds_the_registered_architecture(name: str, tmp_path: Path) -> None:
    path = config_path(name)
    section = model_section(load_yaml(path))
    assert section["class_path"].startswith("scgan_zoo.models."), section["class_path"]
    reference = create_model(TRAINING_VARIANTS.get(name, name))
    cli = parse(["--config", str(path), *isolated(tmp_path)])
    built = cli.model.model
    assert type(built) is type(reference)
    assert section["class_path"] == f"scgan_zoo.models.{type(reference).__name__}"
    assert shapes(built) == shapes(reference)
    # Every constructor argument is spelled out, so --print_config explains the model.
    params = [p for p in inspect.signature(type(reference).__init__).parameters if p != "self"]
    assert sorted(section["init_args"]) == sorted(params)


@pytest.mark.parametrize("name", CONFIG_NAMES)
def test_config_carries_the_paper_training_settings(name: str) -> None:
    cfg = load_yaml(config_path(name))
    task = cfg["model"]["init_args"]
    assert cfg["data"]["batch_size"] == 64
    if name in UNTRAINED:
        assert cfg["model"]["class_path"] == "scgan_zoo.tasks.ForecastEvaluation"
        assert task["eval_samples"] == 20
        return
    if name in ("social_lstm", "social_lstm_eth_ucy"):
        assert cfg["model"]["class_path"] == "scgan_zoo.tasks.SocialLSTMTask"
        assert task["optimizer"] == {"class_path": "torch.optim.RMSprop", "init_args": {"lr": 0.003}}
        assert cfg["trainer"]["gradient_clip_val"] == 10.0
        return
    assert cfg["model"]["class_path"] == "scgan_zoo.tasks.TrajectoryGAN"
    if name == "social_gan_20vp20":  # Social-GAN's own training (see the config's header for the sources)
        assert (task["n_critic"], task["gradient_penalty_weight"], task["adversarial_loss"]) == (1, 0.0, "bce")
        assert (task["generator_clip_norm"], task["variety_loss_weight"], task["variety_samples"]) == (2.0, 1.0, 20)
        assert task["variety_loss_form"] == "sgan"  # sgan's l2 term: summed over the batch, not averaged
        assert [task[o]["init_args"]["lr"] for o in ("generator_optimizer", "critic_optimizer")] == [1e-4, 1e-3]
        return
    assert (task["n_critic"], task["gradient_penalty_weight"]) == (3, 10.0)
    for opt in ("generator_optimizer", "critic_optimizer"):
        assert task[opt]["class_path"] == "torch.optim.Adam"
    expected_variety = {"scgan_l2": (10.0, 3), "social_gan": (1.0, 20)}.get(name, (0.0, task["variety_samples"]))
    assert (task["variety_loss_weight"], task["variety_samples"]) == expected_variety
    args = model_section(cfg)["init_args"]
    if name.startswith("scgan"):
        # the raster geometry is the data's (configs/data/synthetic.yaml writes the paper's 300 x 300 at 0.2 m/px)
        assert (args["height"], args["width"], args["resolution"], args["sigma"]) == (None, None, None, 2.0)


@pytest.mark.parametrize("data_config", DATA_CONFIGS, ids=lambda p: p.stem)
@pytest.mark.parametrize("name", CONFIG_NAMES)
def test_model_configs_combine_with_the_data_configs(name: str, data_config: Path, tmp_path: Path) -> None:
    cli = parse(["--config", str(config_path(name)), "--config", str(data_config), *isolated(tmp_path)])
    data = load_yaml(data_config)["data"]
    assert (cli.datamodule.hparams.root, cli.datamodule.hparams.synthetic) == (data["root"], data["synthetic"])
    assert type(cli.model.model) is type(create_model(TRAINING_VARIANTS.get(name, name)))


# ---------------------------------------------------------------------- tiny end-to-end fit
@pytest.mark.parametrize("name", CONFIG_NAMES)
def test_config_fits_and_validates_on_tiny_data(name: str, tiny_dataset: Path, tmp_path: Path) -> None:
    path = config_path(name)
    cls = model_section(load_yaml(path))["class_path"].rsplit(".", 1)[1]
    prefix = "--model.init_args.model.init_args."
    tiny = [x for k, v in TINY_MODEL_ARGS[cls].items() for x in (prefix + k, yaml_value(v))]
    cli = parse([
        "--config", str(path), *isolated(tmp_path), *tiny,
        "--trainer.max_steps", "2", "--trainer.limit_val_batches", "1", "--trainer.val_check_interval", "null",
        "--trainer.check_val_every_n_epoch", "1", "--data.root", str(tiny_dataset), "--data.synthetic", "null",
        "--data.batch_size", "4", "--data.num_workers", "0", "--data.shuffle_buffer", "8",
        "--model.init_args.eval_samples", "20",
    ])
    if name in UNTRAINED:
        with pytest.raises(RuntimeError, match="not trained"):
            cli.trainer.fit(cli.model, datamodule=cli.datamodule)
        (metrics,) = cli.trainer.validate(cli.model, datamodule=cli.datamodule)
        assert all(torch.isfinite(torch.tensor(metrics[f"val/{key}"])) for key in paper_metrics())
        return
    before = {k: v.clone() for k, v in cli.model.model.state_dict().items()}
    cli.trainer.fit(cli.model, datamodule=cli.datamodule)
    assert cli.trainer.global_step == 2
    if cls != "SocialLSTM":
        n_critic = cli.model.hparams.n_critic
        assert (cli.model.generator_steps, cli.model.critic_steps) == (2, 2 * n_critic)
    after = cli.model.model.state_dict()
    assert any(not torch.equal(before[k], after[k]) for k in before if before[k].is_floating_point())
    (metrics,) = cli.trainer.validate(cli.model, datamodule=cli.datamodule)
    for key in paper_metrics():
        assert torch.isfinite(torch.tensor(metrics[f"val/{key}"])), key
