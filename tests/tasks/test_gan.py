"""`TrajectoryGAN`: step counting, WGAN-GP updates, checkpoints, resume, NaN stop, metrics, predict, DDP."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import numpy as np
import pytest
import torch
from lightning.pytorch.callbacks import Callback, ModelCheckpoint
from lightning.pytorch.loggers import CSVLogger

from scgan_zoo.metrics import paper_metrics
from scgan_zoo.tasks.gan import NonFiniteLossError, TrajectoryGAN
from scgan_zoo.tasks.predict_writer import PredictionWriter, read_predictions
from tests.tasks._data import NaNCritic, RankReport, TinyDataModule, TinyGAN, loader

# SCGAN sized for tests/conftest.py's TINY_RASTER (32 x 32 at 2 m/px, origin (6, 16)).
TINY_SCGAN = dict(
    height=32, width=32, resolution=2.0, origin=(6.0, 16.0), sigma=2.0, noise_dim=4,
    backbone="mobilenetv3_small_050", generator_history_hidden=(16,), generator_decoder_hidden=(32,),
    critic_base_channels=4, critic_num_blocks=3, critic_state_channels=4,
)
TINY_BASELINE = dict(
    height=32, width=32, resolution=2.0, origin=(6.0, 16.0), noise_dim=4, backbone="mobilenetv3_small_050", generator_history_hidden=(16,), generator_decoder_hidden=(32,),
    critic_hidden=(16,), critic_lstm_hidden=8, critic_head_hidden=(8,), critic_scene_base_channels=4,
    critic_scene_num_blocks=3,
)
TINY_SOCIAL_GAN = dict(noise_dim=4, pool_mlp_dim=16, encoder_hidden_dim=8, decoder_hidden_dim=8, mlp_dim=16)


def trainer(**kwargs: Any) -> pl.Trainer:
    args: dict[str, Any] = dict(
        accelerator="cpu", devices=1, logger=False, enable_progress_bar=False, enable_model_summary=False,
        enable_checkpointing=False, limit_val_batches=0, num_sanity_val_steps=0, deterministic=True,
    )
    args.update(kwargs)
    return pl.Trainer(**args)


def params(module: torch.nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in module.state_dict().items()}


def grads(module: torch.nn.Module) -> list[torch.Tensor | None]:
    return [None if p.grad is None else p.grad.clone() for p in module.parameters()]


def same_grads(a: list[torch.Tensor | None], b: list[torch.Tensor | None]) -> bool:
    return all((x is None and y is None) or (x is not None and y is not None and torch.equal(x, y)) for x, y in zip(a, b, strict=True))


class StepRecorder(Callback):
    """Records which network steps on which batch, and that one's step leaves the other's grads alone."""

    def __init__(self) -> None:
        self.events: list[tuple[int, str]] = []
        self.batch_idx = -1
        self.last: dict[str, list[torch.Tensor | None]] = {}
        self.violations: list[str] = []

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx) -> None:
        self.batch_idx = trainer.fit_loop.total_batch_idx

    def on_before_optimizer_step(self, trainer, pl_module, optimizer) -> None:
        gen_opt, critic_opt = (o.optimizer for o in pl_module.optimizers())
        net = {id(critic_opt): "critic", id(gen_opt): "generator"}[id(optimizer)]
        other = "generator" if net == "critic" else "critic"
        self.events.append((self.batch_idx, net))
        now = grads(getattr(pl_module.model, other))
        if not same_grads(self.last.get(other, [None] * len(now)), now):
            self.violations.append(f"{other} grads changed by the {net} step on batch {self.batch_idx}")
        self.last[net] = grads(getattr(pl_module.model, net))
        if any(g is None for g in self.last[net]):
            self.violations.append(f"{net} step on batch {self.batch_idx} without grads for every {net} weight")


@pytest.mark.parametrize(("n_critic", "max_steps", "length"), [(3, 2, 12), (2, 3, 8)])
def test_training_counts_critic_and_generator_steps(n_critic: int, max_steps: int, length: int) -> None:
    pl.seed_everything(0)
    task = TrajectoryGAN(TinyGAN(), n_critic=n_critic)
    before_g, before_c = params(task.model.generator), params(task.model.critic)
    rec = StepRecorder()
    t = trainer(max_steps=max_steps, callbacks=[rec])
    t.fit(task, loader(length=length, batch_size=2))  # (2, 3, 8): 4 batches per epoch, steps cross epochs

    batches = n_critic * max_steps
    expected = []
    for b in range(batches):
        expected.append((b, "critic"))
        if (b + 1) % n_critic == 0:
            expected.append((b, "generator"))
    assert rec.events == expected
    assert rec.violations == []
    assert (task.critic_steps, task.generator_steps) == (batches, max_steps)
    assert t.global_step == max_steps  # max_steps counts generator steps
    assert t.fit_loop.total_batch_idx + 1 == batches
    assert t.callback_metrics["train/critic_steps"].item() == batches
    assert t.callback_metrics["train/generator_steps"].item() == max_steps
    after_g, after_c = params(task.model.generator), params(task.model.critic)
    assert [k for k in before_g if torch.equal(before_g[k], after_g[k])] == []
    # The critic's output bias b cancels in E[D(fake)] - E[D(real)] and does not enter grad_o D, so its
    # gradient is exactly 0 and Adam leaves it alone; every other critic weight moves.
    assert [k for k in before_c if torch.equal(before_c[k], after_c[k])] == ["head.2.bias"]


def test_scgan_l2_adds_weighted_variety_loss_over_three_samples() -> None:
    pl.seed_everything(0)
    task = TrajectoryGAN(TinyGAN(), variety_loss_weight=10.0, variety_samples=3)
    calls: list[int] = []
    forward = task.model.generator.forward
    task.model.generator.forward = lambda batch, num_samples=1, noise=None: (  # type: ignore[method-assign]
        calls.append(num_samples) or forward(batch, num_samples, noise)
    )
    t = trainer(max_steps=1)
    t.fit(task, loader(length=6))
    assert calls == [1, 1, 1, 3]  # a fake per critic step, K = 3 for the generator step
    m = t.callback_metrics
    total = m["train/generator_adversarial_step"] + 10.0 * m["train/variety_loss_step"]
    assert m["train/generator_loss_step"].item() == pytest.approx(total.item(), rel=1e-5)

    pl.seed_everything(0)
    plain = TrajectoryGAN(TinyGAN())
    t = trainer(max_steps=1)
    t.fit(plain, loader(length=6))
    assert "train/variety_loss" not in t.callback_metrics
    assert t.callback_metrics["train/generator_loss_step"].item() == pytest.approx(
        t.callback_metrics["train/generator_adversarial_step"].item()
    )


def test_bce_objective_and_generator_clipping() -> None:
    pl.seed_everything(0)
    task = TrajectoryGAN(TinyGAN(), n_critic=1, gradient_penalty_weight=0.0, adversarial_loss="bce",
                         generator_clip_norm=1e-3)
    norms: list[float] = []

    class Norms(Callback):
        def on_before_optimizer_step(self, trainer, pl_module, optimizer) -> None:
            if optimizer is pl_module.optimizers()[0].optimizer:  # the generator's step
                g = [p.grad for p in pl_module.model.generator.parameters() if p.grad is not None]
                norms.append(float(torch.linalg.vector_norm(torch.stack([torch.linalg.vector_norm(x) for x in g]))))

    t = trainer(max_steps=2, callbacks=[Norms()])
    t.fit(task, loader(length=6))
    m = t.callback_metrics
    assert "train/critic_bce_step" in m and "train/wasserstein_step" not in m and m["train/critic_loss_step"] > 0
    assert len(norms) == 2 and max(norms) <= 1e-3 * (1 + 1e-4)  # clipped before every generator step
    with pytest.raises(ValueError, match="adversarial_loss"):
        TrajectoryGAN(TinyGAN(), adversarial_loss="hinge")
    with pytest.raises(ValueError, match="generator_clip_norm"):
        TrajectoryGAN(TinyGAN(), generator_clip_norm=0.0)


def test_unobserved_future_points_are_masked() -> None:
    # Every other sample has NaN at its two unobserved future points: losses must stay finite.
    pl.seed_everything(0)
    task = TrajectoryGAN(TinyGAN(), variety_loss_weight=10.0)
    seen: list[torch.Tensor] = []
    critic_forward = task.model.critic.forward
    task.model.critic.forward = lambda batch, traj: seen.append(traj.detach()) or critic_forward(batch, traj)  # type: ignore[method-assign]
    t = trainer(max_steps=2)
    t.fit(task, loader(length=12, partly_unobserved=True))
    assert task.generator_steps == 2
    assert all(torch.isfinite(x).all() for x in seen)
    assert all(torch.isfinite(v).all() for v in t.callback_metrics.values())


def test_validation_and_test_log_paper_metrics_and_fit_prints_table(capsys: pytest.CaptureFixture) -> None:
    pl.seed_everything(0)
    task = TrajectoryGAN(TinyGAN(), eval_samples=20)
    calls: list[int] = []
    forward = task.model.generator.forward
    task.model.generator.forward = lambda batch, num_samples=1, noise=None: (  # type: ignore[method-assign]
        calls.append(num_samples) or forward(batch, num_samples, noise)
    )
    t = trainer(max_steps=1, limit_val_batches=2)
    t.fit(task, loader(length=6), loader(length=4, seed=1))
    names = set(paper_metrics().keys()) | {"min20_over_mean3"}
    assert {k[len("val/"):] for k in t.callback_metrics if k.startswith("val/")} == names
    ratio = t.callback_metrics["val/l2_min20_avg"] / t.callback_metrics["val/l2_mean3_avg"]
    torch.testing.assert_close(t.callback_metrics["val/min20_over_mean3"], ratio)
    assert calls.count(20) == 2  # one validation pass of 2 batches, 20 samples each
    out = capsys.readouterr().out
    assert "Validation metrics after 1 generator steps" in out
    assert "val/l2_min20_avg" in out

    results = t.test(task, loader(length=4, seed=2), verbose=False)
    assert {k[len("test/"):] for k in results[0]} == names
    # Independent check of one column: minADE@20 of the logged sample sets is at most meanADE@3.
    assert results[0]["test/l2_min20_avg"] <= results[0]["test/l2_mean3_avg"] + 1e-6


@pytest.mark.parametrize(
    ("name", "kwargs"),
    [("scgan", TINY_SCGAN), ("gan_lstm_concat_scene", TINY_BASELINE), ("social_gan", TINY_SOCIAL_GAN)],
)
def test_zoo_gans_train_one_generator_step(name: str, kwargs: dict) -> None:
    pl.seed_everything(0)
    task = TrajectoryGAN(name, model_kwargs=kwargs, variety_loss_weight=10.0, n_critic=2)
    before = params(task.model)
    t = trainer(max_steps=1)
    t.fit(task, loader(length=4))
    assert (task.critic_steps, task.generator_steps, t.global_step) == (2, 1, 1)
    assert all(torch.isfinite(v).all() for v in t.callback_metrics.values())
    assert t.callback_metrics["train/gradient_penalty_step"] > 0
    after = params(task.model)
    for part in ("generator.", "critic."):
        assert any(not torch.equal(before[k], after[k]) for k in before if k.startswith(part))


def test_load_from_checkpoint_rebuilds_zoo_model(tmp_path: Path) -> None:
    pl.seed_everything(0)
    task = TrajectoryGAN("scgan", model_kwargs=TINY_SCGAN, variety_loss_weight=10.0, n_critic=2)
    ckpt = ModelCheckpoint(dirpath=tmp_path, save_last=True)
    t = trainer(max_steps=1, enable_checkpointing=True, callbacks=[ckpt], logger=CSVLogger(tmp_path))
    t.fit(task, loader(length=4))
    loaded = TrajectoryGAN.load_from_checkpoint(ckpt.last_model_path)
    assert type(loaded.model) is type(task.model)
    assert loaded.hparams.variety_loss_weight == 10.0 and loaded.hparams.n_critic == 2
    assert (loaded.critic_steps, loaded.generator_steps) == (2, 1)
    expected = task.state_dict()
    got = loaded.state_dict()
    assert expected.keys() == got.keys()
    assert all(torch.equal(expected[k], got[k]) for k in expected)


def test_load_from_checkpoint_of_a_module_instance_needs_the_model(tmp_path: Path) -> None:
    pl.seed_everything(0)
    task = TrajectoryGAN(TinyGAN())
    assert "model" not in task.hparams
    ckpt = ModelCheckpoint(dirpath=tmp_path, save_last=True)
    trainer(max_steps=1, enable_checkpointing=True, callbacks=[ckpt]).fit(task, loader(length=6))
    with pytest.raises(ValueError, match="model="):
        TrajectoryGAN.load_from_checkpoint(ckpt.last_model_path)
    loaded = TrajectoryGAN.load_from_checkpoint(ckpt.last_model_path, model=TinyGAN())
    assert all(torch.equal(a, b) for a, b in zip(task.state_dict().values(), loaded.state_dict().values(), strict=True))
    assert loaded.generator_steps == 1


class CaptureOnTrainStart(Callback):
    def on_train_start(self, trainer, pl_module) -> None:
        self.optimizer_states = [copy.deepcopy(o.state_dict()) for o in trainer.optimizers]
        self.counters = (pl_module.critic_steps, pl_module.generator_steps, trainer.global_step)


def assert_same_tree(a: Any, b: Any) -> None:
    if isinstance(a, torch.Tensor):
        assert torch.equal(a, b)
    elif isinstance(a, dict):
        assert a.keys() == b.keys()
        for k in a:
            assert_same_tree(a[k], b[k])
    elif isinstance(a, list | tuple):
        assert len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            assert_same_tree(x, y)
    else:
        assert a == b


def test_resume_restores_optimizers_counters_and_matches_uninterrupted_run(tmp_path: Path) -> None:
    # 12 samples, batch 2 -> 6 batches = 2 generator steps per epoch. Checkpoints every 2 generator steps
    # fall on each epoch's last batch, so an in-order (non-resumable) loader restarts at the right place.
    # (Lightning 2.6 replays one extra batch when resuming max_steps training from an on_train_epoch_end
    # checkpoint, automatic optimization included; a batch-end checkpoint avoids that.)
    def run(max_steps: int, ckpt_path: str | None = None, dirpath: Path | None = None, extra=()) -> TrajectoryGAN:
        pl.seed_everything(0)
        task = TrajectoryGAN(TinyGAN(), variety_loss_weight=1.0)
        callbacks = list(extra)  # no reseeding: the task restores every rank's RNG state on resume
        if dirpath is not None:
            callbacks.append(ModelCheckpoint(dirpath=dirpath, save_last=True, every_n_train_steps=2))
        t = trainer(max_steps=max_steps, callbacks=callbacks, enable_checkpointing=dirpath is not None)
        t.fit(task, loader(length=12, own_generator=True), ckpt_path=ckpt_path)
        assert t.global_step == max_steps
        return task

    run(4, dirpath=tmp_path / "a")
    last = tmp_path / "a" / "last.ckpt"
    saved = torch.load(last, weights_only=False)
    capture = CaptureOnTrainStart()
    resumed = run(6, ckpt_path=str(last), extra=[capture])
    assert capture.counters == (12, 4, 4)
    assert len(capture.optimizer_states) == 2
    for got, want in zip(capture.optimizer_states, saved["optimizer_states"], strict=True):
        assert_same_tree(got, want)
    assert (resumed.critic_steps, resumed.generator_steps) == (18, 6)

    uninterrupted = run(6)
    assert (uninterrupted.critic_steps, uninterrupted.generator_steps) == (18, 6)
    a, b = resumed.state_dict(), uninterrupted.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_nan_loss_stops_training_and_keeps_last_good_checkpoint(tmp_path: Path) -> None:
    # Critic calls: 3 per critic step, 1 per generator step; calls 0..19 cover 6 critic + 2 generator
    # steps, so the 7th critic step is the first to see NaN.
    pl.seed_everything(0)
    task = TrajectoryGAN(TinyGAN(critic=NaNCritic(nan_from_call=20)))
    ckpt = ModelCheckpoint(dirpath=tmp_path, every_n_train_steps=1, save_top_k=-1, save_last=True)
    t = trainer(max_steps=10, enable_checkpointing=True, callbacks=[ckpt])
    with pytest.raises(NonFiniteLossError, match="critic loss") as err:
        t.fit(task, loader(length=24))
    message = str(err.value)
    assert "generator step 2" in message and "critic step 6" in message
    assert "last good checkpoint is kept" in message and "last.ckpt" in message
    saved = sorted(p.name for p in tmp_path.glob("*.ckpt"))
    assert saved == ["epoch=0-step=1.ckpt", "epoch=0-step=2.ckpt", "last.ckpt"]
    last = torch.load(tmp_path / "last.ckpt", weights_only=False)
    assert last["trajectory_gan_counters"] == {"critic_steps": 6, "generator_steps": 2, "train_seed": 0}
    # The failing step was stopped before optimizer.step(): the weights are those of the last checkpoint.
    state = task.state_dict()
    assert all(torch.isfinite(v).all() for v in state.values())
    assert all(torch.equal(state[k], v) for k, v in last["state_dict"].items())


@pytest.mark.parametrize("interval", ["batch", "epoch"])
def test_predict_writer_writes_loadable_npz_atomically(tmp_path: Path, interval: str) -> None:
    pl.seed_everything(0)
    task = TrajectoryGAN(TinyGAN(), predict_samples=5)
    out = tmp_path / "pred"
    t = trainer(callbacks=[PredictionWriter(out, write_interval=interval)])
    t.predict(task, loader(length=6, batch_size=4), return_predictions=False)
    files = sorted(p.name for p in out.iterdir())
    if interval == "batch":
        assert files == ["predictions_rank0_dl0_batch000000.npz", "predictions_rank0_dl0_batch000001.npz"]
    else:
        assert files == ["predictions_rank0.npz"]
    with np.load(out / files[0]) as first:  # plain np.load: no pickled objects inside
        assert first["samples"].dtype == np.float32 and first["samples"].shape[1:] == (5, 8, 2)
    pred = read_predictions(out)
    assert pred["samples"].shape == (6, 5, 8, 2)
    assert pred["scene_id"].tolist() == [f"s{i}" for i in range(6)]
    assert pred["actor_id"].tolist() == [str(i) for i in range(6)]
    assert pred["timestep"].tolist() == [10 + i for i in range(6)]
    np.testing.assert_allclose(pred["origin_world"], [[i, -i] for i in range(6)])
    np.testing.assert_allclose(pred["heading_world"], [0.1 * i for i in range(6)])
    assert np.isfinite(pred["samples"]).all()


def test_predict_step_without_world_pose_in_meta(make_batch) -> None:
    task = TrajectoryGAN(TinyGAN(), predict_samples=3)
    out = task.predict_step(make_batch(batch_size=2), 0)
    assert out["samples"].shape == (2, 3, 8, 2)
    assert out["timestep"].tolist() == [-1, -1]
    assert "origin_world" not in out and "heading_world" not in out


def test_invalid_arguments_are_rejected() -> None:
    with pytest.raises(ValueError, match="n_critic"):
        TrajectoryGAN(TinyGAN(), n_critic=0)
    with pytest.raises(ValueError, match="model_kwargs"):
        TrajectoryGAN(TinyGAN(), model_kwargs={"noise_dim": 2})
    with pytest.raises(ValueError, match="unknown model"):
        TrajectoryGAN("no_such_model")
    with pytest.raises(TypeError, match="generator"):
        TrajectoryGAN(torch.nn.Module())
    with pytest.raises(ValueError, match="write_interval"):
        PredictionWriter("x", write_interval="step")  # type: ignore[arg-type]


@pytest.mark.slow
def test_ddp_two_cpu_ranks_stay_in_sync(tmp_path: Path) -> None:
    # The configs use strategy="ddp_find_unused_parameters_true"; that launches by re-running the script,
    # which pytest cannot be, so the same DDP setup is started with "spawn" here.
    from lightning.pytorch.strategies import DDPStrategy

    pl.seed_everything(0)
    task = TrajectoryGAN(TinyGAN(), variety_loss_weight=10.0)
    initial = params(task)
    strategy = DDPStrategy(find_unused_parameters=True, start_method="spawn", process_group_backend="gloo")
    t = trainer(max_steps=2, devices=2, strategy=strategy, callbacks=[RankReport(str(tmp_path))], deterministic=False)
    t.fit(task, loader(length=16, batch_size=2))  # 4 batches per rank and epoch: the 6 batches cross an epoch
    reports = [torch.load(tmp_path / f"rank{r}.pt", weights_only=False) for r in (0, 1)]
    for rep in reports:
        assert rep["world_size"] == 2
        assert (rep["critic_steps"], rep["generator_steps"], rep["global_step"]) == (6, 2, 2)
    a, b = (rep["state_dict"] for rep in reports)
    # Each rank saw different batches; equal weights mean every gradient (the penalty's double backward
    # included) was averaged across ranks.
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert any(not torch.equal(a[k], initial[k]) for k in a)


def test_lightning_cli_config_is_stored_and_reloaded(tmp_path: Path) -> None:
    from lightning.pytorch.cli import LightningCLI

    args = {
        "model": {
            "model": {"class_path": "tests.tasks._data.TinyGAN", "init_args": {"noise_dim": 3}},
            "n_critic": 2,
            "generator_optimizer": {"class_path": "torch.optim.Adam", "init_args": {"lr": 1e-3, "betas": [0.5, 0.9]}},
        },
        "trainer": {
            "accelerator": "cpu", "max_steps": 1, "logger": False, "enable_progress_bar": False,
            "enable_model_summary": False, "limit_val_batches": 0, "num_sanity_val_steps": 0,
            "default_root_dir": str(tmp_path),
        },
    }
    cli = LightningCLI(TrajectoryGAN, TinyDataModule, run=False, args=args, save_config_callback=None)
    gen_opt, critic_opt = cli.model.configure_optimizers()
    assert (gen_opt.defaults["lr"], gen_opt.defaults["betas"]) == (1e-3, (0.5, 0.9))
    assert (critic_opt.defaults["lr"], critic_opt.defaults["betas"]) == (1e-4, (0.0, 0.9))  # wgan_gp_adam
    cli.trainer.fit(cli.model, datamodule=cli.datamodule)
    path = cli.trainer.checkpoint_callback.best_model_path
    assert path
    loaded = TrajectoryGAN.load_from_checkpoint(path)  # model and optimizers rebuilt from the stored config
    assert isinstance(loaded.model, TinyGAN) and loaded.model.generator.noise_dim == 3
    assert loaded.hparams.n_critic == 2 and loaded.generator_steps == 1
    assert all(torch.equal(a, b) for a, b in zip(cli.model.state_dict().values(), loaded.state_dict().values(), strict=True))
    assert loaded.configure_optimizers()[0].defaults["lr"] == 1e-3


@pytest.mark.parametrize("name,kwargs", [("scgan", TINY_SCGAN), ("gan_concat_scene", TINY_BASELINE)])
def test_critic_losses_equal_the_stacked_input_path(make_batch, name: str, kwargs: dict) -> None:
    """The critic step's loss, penalty and parameter gradients (first order + the penalty's double backward)
    through `critic_scorer` equal those of the per-call critic as it was (`stacked_reference`), in float32."""
    from scgan_zoo.tasks import losses
    from tests.models.test_critics import stacked_reference

    torch.manual_seed(0)
    task = TrajectoryGAN(model=name, model_kwargs=kwargs)
    batch = make_batch(batch_size=4)
    real, weight = task._real_futures(batch)
    fake = real + torch.randn(real.shape, generator=torch.Generator().manual_seed(1))
    critic = task.model.critic
    params = list(critic.parameters())
    with torch.random.fork_rng():
        torch.manual_seed(2)  # the penalty's interpolation factors
        loss, wasserstein, penalty, norm = task.critic_losses(batch, real, fake, weight)
    new_grads = torch.autograd.grad(loss, params)
    with torch.random.fork_rng():
        torch.manual_seed(2)
        ref = lambda t: stacked_reference(critic, batch, t)  # noqa: E731
        ref_w = losses.critic_loss(ref(real), ref(fake), weight)
        ref_gp, ref_norm = losses.gradient_penalty(ref, real, fake, weight, return_norm=True)
    ref_loss = ref_w + task.hparams.gradient_penalty_weight * ref_gp
    ref_grads = torch.autograd.grad(ref_loss, params)
    tol = dict(rtol=1e-4, atol=1e-5)
    for a, b in ((loss, ref_loss), (wasserstein, ref_w), (penalty, ref_gp), (norm, ref_norm)):
        torch.testing.assert_close(a, b, **tol)
    assert penalty > 0
    for a, b in zip(new_grads, ref_grads, strict=True):
        torch.testing.assert_close(a, b, **tol)
