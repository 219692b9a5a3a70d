"""``configs/models/<name>.yaml``: one per registered model, the registered architecture, and a tiny fit.

Everything here is derived from the registry and the configs, so adding a model (README "Development")
touches neither: a config is named after its registered model, or ``<model>_<variant>.yaml`` for another
training of one (the longest registered name it starts with); its ``model.class_path`` is its task, and a
model without parameters is evaluated (`ForecastEvaluation`), never fitted; the fit shrinks each model to
its registered small variant (`scgan_zoo.models.tiny_args`).

Every config is parsed through the real CLI (`scgan_zoo.cli.cli_main(..., run=False)`); the fit test
shrinks the model with command-line overrides and points the data at one tiny synthetic dataset
written once per session (a config that batches whole windows, ``data.batch_by: window``, at a tiny
ETH/UCY-style one of windowed pedestrians), then runs ``trainer.fit`` for 2 generator steps and
``trainer.validate``.
"""

from __future__ import annotations

import importlib
import inspect
from pathlib import Path
from typing import Any

import pytest
import torch
import yaml

from scgan_zoo.cli import cli_main
from scgan_zoo.data.build import (
    EthUcyDatasetConfig,
    SynthDatasetConfig,
    write_eth_ucy_dataset,
    write_synthetic_dataset,
)
from scgan_zoo.metrics import paper_metrics
from scgan_zoo.models import create_model, is_model, list_models, model_module, tiny_args
from scgan_zoo.tasks import ForecastEvaluation, SocialLSTMTask, TrajectoryGAN
from tests.conftest import TINY_FIELD, TINY_RASTER

pytestmark = pytest.mark.filterwarnings("ignore:LightningCLI's args parameter")

REPO = Path(__file__).resolve().parents[1]
MODEL_CONFIGS = REPO / "configs" / "models"
DATA_CONFIGS = sorted((REPO / "configs" / "data").glob("*.yaml"))
CONFIG_NAMES = sorted(p.stem for p in MODEL_CONFIGS.glob("*.yaml"))
HOW_TO = "see README.md, 'Development: adding a model'"
DATA_GIVEN = ("height", "width", "resolution", "origin", "time_layout")  # the data's, when the config says null
TINY_WORLD = {"num_vehicles": [3, 5], "num_pedestrians": [0, 1], "num_cyclists": [0, 0], "num_steps": 70}


def registered_model(name: str) -> str:
    """The registered model that ``configs/models/<name>.yaml`` trains (module docstring)."""
    if is_model(name):
        return name
    bases = [m for m in list_models() if name.startswith(f"{m}_")]
    if not bases:
        pytest.fail(f"configs/models/{name}.yaml names no registered model: register `{name}` with @register_model "
                    f"in its scgan_zoo/models/ file, or name a training variant of a registered model "
                    f"`<model>_<variant>.yaml` ({HOW_TO})")
    return max(bases, key=len)


def resolve(class_path: str) -> type:
    module, _, name = class_path.rpartition(".")
    return getattr(importlib.import_module(module), name)


def is_trainable(model: torch.nn.Module) -> bool:
    return any(p.requires_grad for p in model.parameters())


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


@pytest.fixture(scope="session")
def tiny_windows_dataset(tmp_path_factory) -> Path:
    """ETH/UCY-style windows (`data ethucy`) of 3 to 4 walking pedestrians per split."""
    raw = tmp_path_factory.mktemp("configs_windows_raw")
    for split, peds in (("train", 4), ("val", 3), ("test", 3)):
        (raw / split).mkdir()
        rows = [f"{10 * k}\t{p + 1}\t{0.45 * k + 0.2 * p:.2f}\t{float(p) - 0.03 * k * p:.2f}"
                for k in range(26) for p in range(peds)]
        (raw / split / f"{split}.txt").write_text("\n".join(rows) + "\n")
    out = tmp_path_factory.mktemp("configs_windows")
    write_eth_ucy_dataset(raw, out, EthUcyDatasetConfig(max_neighbors=4))
    return out


# ---------------------------------------------------------------------- registry <-> configs
def test_every_registered_model_has_a_config() -> None:
    missing = [n for n in list_models() if not config_path(n).is_file()]
    assert not missing, (f"registered models without configs/models/<name>.yaml: {missing}; copy the config of a "
                         f"model with the same task and set model.init_args.model to the new class ({HOW_TO})")


@pytest.mark.parametrize("name", CONFIG_NAMES)
def test_every_model_config_names_a_registered_model(name: str) -> None:
    assert is_model(registered_model(name))


@pytest.mark.parametrize("name", CONFIG_NAMES)
def test_config_builds_the_registered_architecture(name: str, tmp_path: Path) -> None:
    path, model = config_path(name), registered_model(name)
    section = model_section(load_yaml(path))
    reference = create_model(model)
    where = f"configs/models/{name}.yaml: model.init_args.model"
    assert resolve(section["class_path"]) is type(reference), (
        f"{where}.class_path is {section['class_path']}, but the registered `{model}` ({model_module(model)}) "
        f"builds {type(reference).__module__}.{type(reference).__name__}: name that class")
    cli = parse(["--config", str(path), *isolated(tmp_path)])
    built = cli.model.model
    assert type(built) is type(reference)
    assert shapes(built) == shapes(reference), f"{where}.init_args build another network than create_model({model!r})"
    # Every constructor argument is spelled out, so --print_config explains the model.
    params = [p for p in inspect.signature(type(reference).__init__).parameters if p != "self"]
    missing, extra = sorted(set(params) - set(section["init_args"])), sorted(set(section["init_args"]) - set(params))
    assert not missing and not extra, (f"{where}.init_args must spell out every argument of "
                                       f"{type(reference).__name__}: missing {missing}, unknown {extra}")
    given = {k: section["init_args"][k] for k in DATA_GIVEN if section["init_args"].get(k, None) is not None}
    assert not given, f"{where}.init_args {sorted(given)} must be null: the command line gives the data's"


@pytest.mark.parametrize("name", CONFIG_NAMES)
def test_the_task_suits_the_model(name: str) -> None:
    model, cfg = registered_model(name), load_yaml(config_path(name))
    task, net = resolve(cfg["model"]["class_path"]), create_model(model)
    where = f"configs/models/{name}.yaml: model.class_path is {cfg['model']['class_path']}"
    if not is_trainable(net):
        assert task is ForecastEvaluation, (f"{where}, but `{model}` has no parameters: nothing to train, so "
                                            f"its task is scgan_zoo.tasks.ForecastEvaluation ({HOW_TO})")
        return
    assert task is not ForecastEvaluation, f"{where}, which trains nothing, but `{model}` has parameters"
    assert tiny_args(model), (f"`{model}` has parameters but no small variant: declare @register_model(tiny={{...}}) "
                              f"in {model_module(model)} with narrow networks, which this file fits in seconds ({HOW_TO})")


@pytest.mark.parametrize("name", CONFIG_NAMES)
def test_config_carries_the_paper_training_settings(name: str) -> None:
    cfg = load_yaml(config_path(name))
    task = cfg["model"]["init_args"]
    task_cls = resolve(cfg["model"]["class_path"])
    where = f"configs/models/{name}.yaml ({task_cls.__name__})"
    assert cfg["data"].get("batch_size") == 64, f"{where}: data.batch_size is the paper's 64"
    if task_cls is ForecastEvaluation:
        assert task.get("eval_samples") == 20, f"{where}: model.init_args.eval_samples is 20 (the paper's min@20)"
        return
    if task_cls is SocialLSTMTask:
        assert task["optimizer"] == {"class_path": "torch.optim.RMSprop", "init_args": {"lr": 0.003}}, where
        assert cfg["trainer"]["gradient_clip_val"] == 10.0, where
        if name == "social_lstm_eth_ucy_joint":  # the original's joint training over whole windows (config header)
            args = model_section(cfg)["init_args"]
            assert cfg["data"]["batch_by"] == "window"
            assert (args["frame"], args["teacher_forcing"]) == ("world", "window")
        return
    assert task_cls is TrajectoryGAN, f"{where}: a task this test does not know; add its settings' checks here"
    if name in ("social_gan_20vp20", "social_gan_20vp20_released"):  # Social-GAN's own training (config header)
        assert (task["n_critic"], task["gradient_penalty_weight"], task["adversarial_loss"]) == (1, 0.0, "bce")
        assert (task["generator_clip_norm"], task["variety_loss_weight"], task["variety_samples"]) == (2.0, 1.0, 20)
        # sgan's l2 term: summed over the batch, not averaged (per window where the batches are whole windows)
        assert task["variety_loss_form"] == ("sgan" if name == "social_gan_20vp20" else "sgan_window")
        assert [task[o]["init_args"]["lr"] for o in ("generator_optimizer", "critic_optimizer")] == [1e-4, 1e-3]
        if name == "social_gan_20vp20_released":  # sgan's batches of windows, global noise and critic, frame
            args = model_section(cfg)["init_args"]
            assert cfg["data"]["batch_by"] == "window"
            assert (args["noise_mix"], args["critic_pooling"], args["input_frame"]) == ("window", "global", "sgan")
        return
    paper = ("the zoo trains every GAN as the paper does (n_critic 3, gradient penalty 10, Adam, no variety loss "
             "unless the model's paper has one); a GAN trained otherwise says so here, as social_gan_20vp20 does")
    assert (task.get("n_critic"), task.get("gradient_penalty_weight")) == (3, 10.0), f"{where}: {paper}"
    for opt in ("generator_optimizer", "critic_optimizer"):
        assert (task.get(opt) or {}).get("class_path") == "torch.optim.Adam", f"{where}: {paper}"
    expected_variety = {"scgan_l2": (10.0, 3), "social_gan": (1.0, 20)}.get(name, (0.0, task.get("variety_samples")))
    assert (task.get("variety_loss_weight"), task.get("variety_samples")) == expected_variety, f"{where}: {paper}"
    args = model_section(cfg)["init_args"]
    if "sigma" in args:  # the rasterizing critics: the paper's 2 m
        assert args["sigma"] == 2.0


@pytest.mark.parametrize("data_config", DATA_CONFIGS, ids=lambda p: p.stem)
@pytest.mark.parametrize("name", CONFIG_NAMES)
def test_model_configs_combine_with_the_data_configs(name: str, data_config: Path, tmp_path: Path) -> None:
    cli = parse(["--config", str(config_path(name)), "--config", str(data_config), *isolated(tmp_path)])
    data = load_yaml(data_config)["data"]
    assert (cli.datamodule.hparams.root, cli.datamodule.hparams.synthetic) == (data["root"], data["synthetic"])
    assert type(cli.model.model) is type(create_model(registered_model(name)))


def test_the_world_v2_data_config_is_the_synthetic_one_in_the_version_2_world() -> None:
    from scgan_zoo.sources.synthetic import WORLD_V2_OPTIONS, SyntheticWorldConfig

    v2, now = (load_yaml(REPO / "configs" / "data" / f"{n}.yaml")["data"] for n in ("synthetic_world_v2", "synthetic"))
    world = v2["synthetic"].pop("world")
    assert SyntheticWorldConfig(**world) == SyntheticWorldConfig(**WORLD_V2_OPTIONS) and set(world) == set(WORLD_V2_OPTIONS)
    assert {**v2, "root": None} == {**now, "root": None} and v2["root"] != now["root"]


# ---------------------------------------------------------------------- tiny end-to-end fit
@pytest.mark.parametrize("name", CONFIG_NAMES)
def test_config_fits_and_validates_on_tiny_data(name: str, request: pytest.FixtureRequest, tmp_path: Path) -> None:
    path = config_path(name)
    windows = load_yaml(path)["data"].get("batch_by") == "window"
    tiny_dataset = request.getfixturevalue("tiny_windows_dataset" if windows else "tiny_dataset")
    prefix = "--model.init_args.model.init_args."
    tiny = [x for k, v in tiny_args(registered_model(name)).items() for x in (prefix + k, yaml_value(v))]
    cli = parse([
        "--config", str(path), *isolated(tmp_path), *tiny,
        "--trainer.max_steps", "2", "--trainer.limit_val_batches", "1", "--trainer.val_check_interval", "null",
        "--trainer.check_val_every_n_epoch", "1", "--data.root", str(tiny_dataset), "--data.synthetic", "null",
        "--data.batch_size", "2" if windows else "4", "--data.num_workers", "0", "--data.shuffle_buffer", "8",
        "--model.init_args.eval_samples", "20",
    ])
    geometry = getattr(cli.model.model, "geometry", None)  # the raster models take the data's (the configs say null)
    if not windows:
        assert geometry in (None, TINY_RASTER), f"configs/models/{name}.yaml: the model has {geometry}, the data {TINY_RASTER}"
    if isinstance(cli.model, ForecastEvaluation):
        with pytest.raises(RuntimeError, match="not trained"):
            cli.trainer.fit(cli.model, datamodule=cli.datamodule)
        (metrics,) = cli.trainer.validate(cli.model, datamodule=cli.datamodule)
        assert all(torch.isfinite(torch.tensor(metrics[f"val/{key}"])) for key in paper_metrics())
        return
    before = {k: v.clone() for k, v in cli.model.model.state_dict().items()}
    cli.trainer.fit(cli.model, datamodule=cli.datamodule)
    assert cli.trainer.global_step == 2
    if isinstance(cli.model, TrajectoryGAN):
        n_critic = cli.model.hparams.n_critic
        assert (cli.model.generator_steps, cli.model.critic_steps) == (2, 2 * n_critic)
    after = cli.model.model.state_dict()
    assert any(not torch.equal(before[k], after[k]) for k in before if before[k].is_floating_point())
    (metrics,) = cli.trainer.validate(cli.model, datamodule=cli.datamodule)
    for key in paper_metrics():
        if windows and key.startswith("or"):  # map-less pedestrians: the off-road metrics are NaN by design
            assert torch.isnan(torch.tensor(metrics[f"val/{key}"])), key
            continue
        assert torch.isfinite(torch.tensor(metrics[f"val/{key}"])), key
