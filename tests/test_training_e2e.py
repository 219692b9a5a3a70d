"""End to end through the real command line and datamodule: resume continues exactly; DDP on 2 CPUs."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
import yaml

from scgan_zoo.cli import cli_main
from scgan_zoo.data.build import SynthDatasetConfig, write_synthetic_dataset
from scgan_zoo.schema import TimeLayout

ROOT = Path(__file__).resolve().parents[1]
RASTER = dict(height=32, width=32, resolution=2.0, origin=[6, 16])


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("synth")
    write_synthetic_dataset(root, SynthDatasetConfig(
        scenes=6, seed=3, time_stride=20, scenes_per_shard=1, raster_height=32, raster_width=32,
        raster_resolution=2.0, raster_origin=(6, 16), field_height=30, field_width=20, field_resolution=5.0,
        field_origin=(10, 10), max_neighbors=4))
    return root


def tiny_config(tmp_path: Path, dataset: Path, name: str = "tiny.yaml", **trainer) -> Path:
    """configs/quickstart.yaml shrunk to a tiny model and the tiny dataset."""
    cfg = yaml.safe_load((ROOT / "configs" / "quickstart.yaml").read_text())
    model = cfg["model"]["init_args"]["model"]["init_args"]
    model.update(RASTER, noise_dim=4, generator_history_hidden=[16], generator_decoder_hidden=[16],
                 critic_base_channels=4, critic_num_blocks=3, critic_state_channels=4)
    cfg["trainer"].update(accelerator="cpu", enable_progress_bar=False, enable_model_summary=False,
                          default_root_dir=str(tmp_path), logger=False, num_sanity_val_steps=0,
                          limit_val_batches=1, **trainer)
    cfg["trainer"]["callbacks"] = [{
        "class_path": "lightning.pytorch.callbacks.ModelCheckpoint",
        "init_args": {"dirpath": str(tmp_path / "ckpt"), "save_last": True, "every_n_train_steps": 2,
                      "save_top_k": -1},
    }]
    cfg["model"]["init_args"]["eval_samples"] = 20
    cfg["data"] = {"root": str(dataset), "batch_size": 4, "num_workers": 0, "epoch_batches": 50,
                   "shuffle_buffer": 16, "seed": 1}
    tmp_path.mkdir(parents=True, exist_ok=True)
    path = tmp_path / name
    path.write_text(yaml.safe_dump(cfg))
    return path


def fit(config: Path, max_steps: int, ckpt_path: str | None = None):
    cli = cli_main(["--config", str(config), "--trainer.max_steps", str(max_steps)], run=False)
    cli.trainer.fit(cli.model, datamodule=cli.datamodule, ckpt_path=ckpt_path)
    return cli


def test_resume_mid_epoch_continues_exactly(tmp_path, dataset):
    # Validation every 6 batches (= every 2 generator steps, like the checkpoints): evaluation draws must
    # not shift the training random stream, or the resumed run would diverge.
    ref = fit(tiny_config(tmp_path / "ref", dataset, val_check_interval=6, check_val_every_n_epoch=None), max_steps=6)
    cfg = tiny_config(tmp_path / "run", dataset, val_check_interval=6, check_val_every_n_epoch=None)
    first = fit(cfg, max_steps=4)
    assert first.model.generator_steps == 4 and first.model.critic_steps == 12
    last = tmp_path / "run" / "ckpt" / "last.ckpt"
    state = torch.load(last, weights_only=False)["loops"]["fit_loop"]["state_dict"]["combined_loader"]
    assert state == [{"epoch": 0, "batches_consumed": 12}]  # mid-epoch: 12 of 50 batches
    resumed = fit(cfg, max_steps=6, ckpt_path=str(last))
    assert resumed.model.generator_steps == 6 and resumed.model.critic_steps == 18
    for (k, a), (_, b) in zip(ref.model.state_dict().items(), resumed.model.state_dict().items(), strict=True):
        assert torch.equal(a, b), k


def test_geometry_mismatch_is_a_clear_error(tmp_path, dataset):
    cfg = tiny_config(tmp_path, dataset)
    cli = cli_main(["--config", str(cfg), "--trainer.max_steps", "1",
                    "--model.init_args.model.init_args.resolution", "1.0"], run=False)
    with pytest.raises(ValueError, match="raster geometry"):
        cli.trainer.fit(cli.model, datamodule=cli.datamodule)


@pytest.mark.parametrize("override", [("resolution", "1.0"), ("height", "48")])
def test_predict_and_calling_the_task_refuse_another_geometry(tmp_path, dataset, override):
    # Resolution: the same raster size, told apart by the geometry in meta; size: told apart on every batch.
    cfg = tiny_config(tmp_path, dataset)
    cli = cli_main(["--config", str(cfg), f"--model.init_args.model.init_args.{override[0]}", override[1]], run=False)
    with pytest.raises(ValueError, match="geometry"):
        cli.trainer.predict(cli.model, datamodule=cli.datamodule)
    batch = next(iter(cli.datamodule.test_dataloader()))
    batch = cli.datamodule.on_after_batch_transfer(batch, 0)
    with pytest.raises(ValueError, match="geometry"):
        cli.model(batch, num_samples=2)


LAYOUT = TimeLayout(history_steps=3, history_dt=0.2, future_steps=6, future_dt=0.5)


@pytest.fixture(scope="module")
def layout_dataset(tmp_path_factory) -> Path:
    """The tiny world written in another time layout (3 states 0.2 s apart, 6 points 0.5 s apart)."""
    root = tmp_path_factory.mktemp("synth_layout")
    write_synthetic_dataset(root, SynthDatasetConfig(
        scenes=4, seed=3, time_stride=20, scenes_per_shard=1, raster_height=32, raster_width=32,
        raster_resolution=2.0, raster_origin=(6, 16), field_height=30, field_width=20, field_resolution=5.0,
        field_origin=(10, 10), max_neighbors=4, **LAYOUT.to_dict()))
    return root


def test_scgan_runs_end_to_end_on_another_time_layout(tmp_path, layout_dataset):
    # The config leaves time_layout unset: the model takes the manifest's; fit, test and predict run on it.
    cfg = tiny_config(tmp_path, layout_dataset)
    cli = fit(cfg, max_steps=2)
    model = cli.model.model
    assert model.time_layout == LAYOUT and model.generator.future_steps == 6 and model.critic.in_chans == 3 + 6
    (metrics,) = cli.trainer.test(cli.model, datamodule=cli.datamodule, verbose=False)
    assert all(torch.isfinite(torch.tensor(v)) for v in metrics.values()) and "test/l2_min20_final" in metrics
    out = cli.trainer.predict(cli.model, datamodule=cli.datamodule)
    assert out[0]["samples"].shape[1:] == (cli.model.hparams.predict_samples, 6, 2)
    batch = cli.datamodule.on_after_batch_transfer(next(iter(cli.datamodule.test_dataloader())), 0)
    assert batch.time_layout == LAYOUT and batch.history.shape[1] == 3


def test_a_model_of_another_time_layout_is_refused(tmp_path, layout_dataset):
    cfg = tiny_config(tmp_path, layout_dataset)
    paper = "{history_steps: 5, history_dt: 0.1, future_steps: 8, future_dt: 0.5}"
    cli = cli_main(["--config", str(cfg), "--trainer.max_steps", "1", "--model.init_args.model.init_args.time_layout",
                    paper], run=False)
    with pytest.raises(ValueError, match=r"time layout \(3 past states 0.2 s apart.*differs from the model's \(5 past"):
        cli.trainer.fit(cli.model, datamodule=cli.datamodule)


@pytest.mark.slow
def test_ddp_two_cpu_processes_through_the_cli(tmp_path, dataset):
    cfg = tiny_config(tmp_path, dataset, check_val_every_n_epoch=1)
    cmd = [sys.executable, "-m", "scgan_zoo", "fit", "--config", str(cfg), "--trainer.max_steps", "2",
           "--trainer.devices", "2", "--data.epoch_batches", "6"]
    # A clean environment: in-process runs of this session may have set Lightning's DDP variables.
    env = {k: v for k, v in os.environ.items()
           if k not in ("MASTER_ADDR", "MASTER_PORT", "WORLD_SIZE", "RANK", "LOCAL_RANK", "NODE_RANK")}
    run = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=300, env=env)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    assert "world_size: 2" in run.stderr or "MEMBER: 2/2" in run.stderr + run.stdout
    ckpt = torch.load(tmp_path / "ckpt" / "last.ckpt", weights_only=False)
    assert ckpt["global_step"] == 2
    assert "Validation metrics after 2 generator steps" in run.stdout


def _train_losses(cfg: Path, *overrides: str, steps: int = 3) -> dict[str, float]:
    cli = cli_main(["--config", str(cfg), "--trainer.max_steps", str(steps), "--trainer.limit_val_batches", "0",
                    "--trainer.log_every_n_steps", "1", *overrides], run=False)
    cli.trainer.fit(cli.model, datamodule=cli.datamodule)
    keys = ("train/critic_loss_epoch", "train/gradient_penalty_epoch", "train/generator_loss_epoch",
            "train/variety_loss_epoch")
    return {k: float(cli.trainer.callback_metrics[k]) for k in keys}


def test_bf16_mixed_sc_gan_training_stays_close_to_float32(tmp_path, dataset):
    # autocast on the CPU too: the rasterizer, the critic and the penalty's double backward in bfloat16
    fp32 = _train_losses(tiny_config(tmp_path / "fp32", dataset))
    bf16 = _train_losses(tiny_config(tmp_path / "bf16", dataset), "--trainer.precision", "bf16-mixed")
    for k, v in fp32.items():
        assert math.isfinite(bf16[k]) and bf16[k] == pytest.approx(v, rel=0.05), k


def test_compiled_networks_train_like_the_eager_ones(tmp_path, dataset):
    eager = _train_losses(tiny_config(tmp_path / "eager", dataset), steps=2)
    compiled = _train_losses(tiny_config(tmp_path / "compiled", dataset), "--model.init_args.compile_backend",
                             "aot_eager", steps=2)
    for k, v in eager.items():
        assert compiled[k] == pytest.approx(v, rel=1e-4), k
