"""The collapse diagnostics and remedies of `TrajectoryGAN` (issue 24): with the options off, training is a plain
WGAN-GP step by step (against a naive reference written here); each option changes what it says it does."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import pytest
import torch
from torch.utils.data import DataLoader

from scgan_zoo.batch import Batch
from scgan_zoo.models.gan import GANModel
from scgan_zoo.tasks import losses
from scgan_zoo.tasks.gan import TrajectoryGAN
from scgan_zoo.tasks.randomness import step_seed
from tests.models.test_critics import sc_critic
from tests.tasks._data import TinyGAN, TinyGenerator, loader
from tests.tasks.test_gan import params, trainer

REPO = Path(__file__).resolve().parents[2]


def naive_wgan_gp(
    model: torch.nn.Module, batches: list[Batch], *, seed: int, n_critic: int, lam: float = 10.0,
    diversity: float = 0.0, clip: float | None = None, packing: int = 1,
) -> torch.nn.Module:
    """WGAN-GP (Gulrajani et al. 2017, Algorithm 1) written out with no code of the task: one critic update per
    batch, a generator update after every ``n_critic``-th, Adam(1e-4, (0, 0.9)) for both, every step's random
    numbers drawn under ``step_seed(seed, 0, critic step)`` (the task's convention) in the order the task draws
    them (the fake's noise, then the penalty's epsilons). Actors with an unobserved future point count 0 in the
    adversarial terms. ``diversity``: DSGAN's term over two samples per actor, by loops; ``packing``: PacGAN's
    packs of consecutive rows (a pack counts when all its rows do; one epsilon and one gradient norm per pack)."""
    model = copy.deepcopy(model)

    def train_only(net: torch.nn.Module) -> None:  # the other network frozen, as WGAN-GP implementations do
        for part in (model.generator, model.critic):
            part.requires_grad_(part is net)

    g_opt = torch.optim.Adam(model.generator.parameters(), lr=1e-4, betas=(0.0, 0.9))
    c_opt = torch.optim.Adam(model.critic.parameters(), lr=1e-4, betas=(0.0, 0.9))
    for step, batch in enumerate(batches):
        B = len(batch)
        real = torch.where(batch.future_valid[..., None], batch.future, torch.zeros_like(batch.future))
        w = batch.future_valid.all(dim=-1).float()
        complete = B // packing
        if packing > 1:
            per_pack = w[: complete * packing].view(complete, packing).min(dim=1).values
            w = torch.cat((per_pack.repeat_interleave(packing), torch.zeros(B - complete * packing)))

        def wmean(values: torch.Tensor, weight: torch.Tensor = w) -> torch.Tensor:
            return (values * weight).sum() / weight.sum().clamp_min(1.0)

        with torch.random.fork_rng():
            torch.manual_seed(step_seed(seed, 0, step))
            with torch.no_grad():
                fake = model.generator(batch, num_samples=1)[:, 0]
            train_only(model.critic)
            # the critic on the real, then the generated, then the interpolated trajectories: the task's order, which
            # fixes the order in which the backward pass sums each weight's three gradients (floats: not associative)
            real_scores = model.critic(batch, real)
            fake_scores = model.critic(batch, fake)
            eps = torch.rand(-(-B // packing)).repeat_interleave(packing)[:B].view(B, 1, 1)
            inter = (eps * real + (1 - eps) * fake).requires_grad_(True)
            # each complete pack's score once (its first row carries it); a pack's score depends on its own rows
            # only, so the gradient of the sum holds each pack's gradient on its rows
            pack_scores = model.critic(batch, inter)[::packing][:complete]
            (g,) = torch.autograd.grad(pack_scores.sum(), inter, create_graph=True)
            norms = torch.linalg.vector_norm(g[: complete * packing].reshape(complete, -1), dim=1)  # per pack
            penalty = wmean((norms - 1) ** 2, w[::packing][:complete])
            loss = wmean(fake_scores) - wmean(real_scores) + lam * penalty
            c_opt.zero_grad()
            loss.backward()
            c_opt.step()
            if (step + 1) % n_critic:
                continue
            train_only(model.generator)
            if diversity > 0:
                noise = torch.randn(B, 2, model.generator.noise_dim)
                samples = model.generator(batch, noise=noise)
            else:
                samples = model.generator(batch, num_samples=1)
            loss = -wmean(model.critic(batch, samples[:, 0]))
            if diversity > 0:
                ratios = []
                for b in range(B):
                    d_x = torch.stack([torch.dist(samples[b, 0, t], samples[b, 1, t]) for t in range(samples.shape[2])])
                    ratio = d_x.mean() / torch.dist(noise[b, 0], noise[b, 1])
                    ratios.append(ratio if clip is None else torch.clamp(ratio, max=clip))
                loss = loss - diversity * torch.stack(ratios).mean()
            g_opt.zero_grad()
            loss.backward()
            g_opt.step()
    return model


def _fit(task: TrajectoryGAN, batches: list[Batch], steps: int, **kwargs: Any) -> pl.Trainer:
    t = trainer(max_steps=steps, **kwargs)
    t.fit(task, DataLoader(batches, batch_size=None, collate_fn=lambda b: b))  # these batches, in this order
    return t


def _assert_same_weights(task: TrajectoryGAN, initial: torch.nn.Module, reference: torch.nn.Module,
                         rtol: float = 1e-5, atol: float = 1e-6) -> None:
    got, want, before = params(task.model), params(reference), params(initial)
    assert got.keys() == want.keys()
    moved = [k for k in got if not torch.equal(got[k], before[k])]
    assert moved, "training changed nothing"
    for k in got:
        torch.testing.assert_close(got[k], want[k], rtol=rtol, atol=atol, msg=k)


def _task(model: torch.nn.Module, **kwargs: Any) -> tuple[TrajectoryGAN, torch.nn.Module]:
    """The task (n_critic 2) and a copy of its model before training."""
    task = TrajectoryGAN(model, n_critic=2, **kwargs)
    return task, copy.deepcopy(task.model)


@pytest.fixture
def default_dtype(request: pytest.FixtureRequest):
    """``torch.set_default_dtype(request.param)`` for the test (the noise the task draws follows it), restored."""
    before = torch.get_default_dtype()
    torch.set_default_dtype(request.param)
    yield request.param
    torch.set_default_dtype(before)


# The SC-GAN's critic step scores real, fake and interpolates against one `condition` (critic_scorer); the naive
# reference calls the critic three times, so the backward pass sums the same gradients in another order. In
# float32 that rounding (~1e-7 relative) reaches the generator's normalization biases, whose true gradient is 0
# (a later normalization removes them): Adam (beta1 0) turns such noise into steps of ~lr = 1e-4 of either sign,
# so the float32 weights there differ by ~lr. In float64 the noise is ~1e-17, below Adam's eps, and the weights
# agree to ~2e-12: compared at rtol 1e-7 / atol 1e-10. The tiny GAN's critic has no condition/score split: same
# order, float32, 1e-5 / 1e-6 as the other tests.
@pytest.mark.parametrize(("model", "default_dtype", "tol"), [
    ("tiny", torch.float32, dict(rtol=1e-5, atol=1e-6)),
    ("scgan", torch.float64, dict(rtol=1e-7, atol=1e-10)),
], ids=["tiny", "scgan"], indirect=["default_dtype"])
def test_with_the_options_off_training_is_a_naive_wgan_gp(model: str, default_dtype: torch.dtype, tol: dict) -> None:
    from tests.tasks.test_gan import TINY_SCGAN

    pl.seed_everything(0)
    net = TinyGAN() if model == "tiny" else TrajectoryGAN("scgan", model_kwargs=TINY_SCGAN).model
    task, initial = _task(net, diversity_loss_weight=0.0, diversity_clip=None)  # the options, explicitly off
    assert next(task.model.parameters()).dtype == default_dtype
    batches = [b.apply(lambda t: t.to(default_dtype) if t.is_floating_point() else t)
               for b in loader(length=16, batch_size=4, partly_unobserved=True)]
    _fit(task, batches, steps=2)  # 4 critic steps, 2 generator steps
    assert (task.critic_steps, task.generator_steps) == (4, 2)
    _assert_same_weights(task, initial, naive_wgan_gp(initial, batches, seed=task.train_seed, n_critic=2), **tol)


def test_diversity_term_is_dsgans_against_a_naive_reference() -> None:
    pl.seed_everything(0)
    task, initial = _task(TinyGAN(), diversity_loss_weight=5.0, diversity_clip=0.05)
    batches = list(loader(length=16, batch_size=4, partly_unobserved=True))
    t = _fit(task, batches, steps=2)
    _assert_same_weights(task, initial, naive_wgan_gp(initial, batches, seed=task.train_seed, n_critic=2,
                                             diversity=5.0, clip=0.05))
    m = t.callback_metrics
    total = m["train/generator_adversarial_step"] + 5.0 * m["train/diversity_loss_step"]
    assert m["train/generator_loss_step"].item() == pytest.approx(total.item(), rel=1e-5)
    assert -0.05 <= m["train/diversity_loss_step"].item() < 0  # -mean of ratios clipped at 0.05
    # the reference differs without the term: the option is not a no-op
    plain = naive_wgan_gp(initial, batches, seed=task.train_seed, n_critic=2)
    assert any(not torch.equal(a, b) for a, b in zip(params(task.model).values(), params(plain).values(), strict=True))


def test_diversity_term_makes_the_samples_move_with_z_in_a_short_run() -> None:
    """DSGAN's term raises the generator's z-sensitivity on a fixed batch in a few steps; without it the same
    seeded run does not."""
    from scgan_zoo.metrics import z_sensitivity

    def sensitivity(task: TrajectoryGAN) -> float:
        batch = next(iter(loader(length=8, batch_size=8, seed=5)))
        noise = torch.randn(8, 6, task.model.generator.noise_dim, generator=torch.Generator().manual_seed(3))
        with torch.no_grad():
            return z_sensitivity(task.model.generator(batch, noise=noise), noise).mean().item()

    fast = lambda p: torch.optim.Adam(p, lr=1e-2, betas=(0.0, 0.9))  # noqa: E731
    runs = {}
    for weight in (0.0, 10.0):
        pl.seed_everything(0)
        task = TrajectoryGAN(TinyGAN(), n_critic=1, diversity_loss_weight=weight, generator_optimizer=fast)
        before = sensitivity(task)
        t = _fit(task, list(loader(length=6)), steps=6)
        runs[weight] = (before, sensitivity(task), set(t.callback_metrics))
    (b0, a0, names0), (b1, a1, names1) = runs[0.0], runs[10.0]
    assert b0 == pytest.approx(b1)  # the same initialization
    assert a1 > 1.5 * b1 and a1 > 1.5 * a0, runs
    assert "train/diversity_loss" in names1 and "train/diversity_loss" not in names0


def _one_unobserved_row(batches: list[Batch], row: int = 3) -> list[Batch]:
    """``batches`` with the last future point of ``row`` unobserved (with packs of 2: pack (2, 3) does not count,
    pack (0, 1) does)."""
    for batch in batches:
        batch.future_valid[row, -1] = False
        batch.future[row, -1] = float("nan")
    return batches


def _packed_gan(packing: int) -> GANModel:
    return GANModel(TinyGenerator(noise_dim=4), sc_critic(packing=packing))


def test_packed_critic_trains_as_a_naive_pacgan() -> None:
    """PacGAN: packs of 2 consecutive rows (the 5th row of each batch of 5 in no complete pack), the penalty per
    pack, a pack counted when all its rows are; equal to the naive reference step by step."""
    pl.seed_everything(0)
    task, initial = _task(_packed_gan(2))
    assert task.gradient_penalty_fn.func is losses.packed_gradient_penalty
    batches = _one_unobserved_row(list(loader(length=20, batch_size=5)))
    _fit(task, batches, steps=2)
    _assert_same_weights(task, initial, naive_wgan_gp(initial, batches, seed=task.train_seed, n_critic=2, packing=2))


def _naive_fake_gradient_norm(critic: torch.nn.Module, batch: Batch, fake: torch.Tensor, weight: torch.Tensor,
                              packing: int) -> float:
    """Mean over the counted rows (packs) of ``||dD/d fake||`` (a pack's: over all its rows' coordinates)."""
    fake = fake.detach().requires_grad_(True)
    scores = critic(batch, fake)
    norms = []
    for p in range(len(batch) // packing):
        if weight[p * packing] > 0:
            (g,) = torch.autograd.grad(scores[p * packing], fake, retain_graph=True)
            norms.append(torch.linalg.vector_norm(g[p * packing:(p + 1) * packing]).item())
    return sum(norms) / len(norms)


@pytest.mark.parametrize(("packing", "adversarial_loss"), [(1, "wasserstein"), (1, "bce"), (2, "wasserstein")])
def test_fake_gradient_norm_is_read_off_the_generator_backward(packing: int, adversarial_loss: str) -> None:
    torch.manual_seed(0)
    task = TrajectoryGAN(_packed_gan(packing), adversarial_loss=adversarial_loss,
                         gradient_penalty_weight=0.0 if adversarial_loss == "bce" else 10.0)
    batch = _one_unobserved_row([next(iter(loader(length=7, batch_size=7)))])[0]
    _, weight = task._real_futures(batch)
    samples = task.model.generator(batch, num_samples=3)
    fake = samples[:, 0]
    scores = task.model.critic(batch, fake)
    mean_norm = task._watch_fake_gradient(fake, scores)
    assert mean_norm().item() == 0.0  # before the backward
    variety, _ = losses.variety_loss(samples, batch.future, batch.future_valid)
    (task.generator_loss_fn(scores, weight) + 10.0 * variety).backward()  # the variety term reaches samples only
    expected = _naive_fake_gradient_norm(task.model.critic, batch, fake, weight, packing)
    assert mean_norm().item() == pytest.approx(expected, rel=1e-5)


def test_diagnostics_are_logged_and_leave_training_alone() -> None:
    """``train/critic_grad_norm_fake`` every generator step and ``val/z_sensitivity`` in validation; training with
    validation (and its z-sensitivity draw) ends in the same weights as without."""
    runs = {}
    for val in (0, 2):
        pl.seed_everything(0)
        task = TrajectoryGAN(TinyGAN(), n_critic=2)
        t = trainer(max_steps=4, limit_val_batches=val, val_check_interval=2, check_val_every_n_epoch=None)
        t.fit(task, loader(length=8), loader(length=4, seed=1) if val else None)
        runs[val] = (params(task.model), t.callback_metrics)
    for k, v in runs[0][0].items():
        assert torch.equal(v, runs[2][0][k]), k
    m = runs[2][1]
    assert 0 < m["train/critic_grad_norm_fake_step"].item() < float("inf")
    assert 0 < m["val/z_sensitivity"].item() < float("inf")
    assert "val/z_sensitivity" not in runs[0][1]


def test_z_sensitivity_of_a_generator_that_ignores_z_is_zero() -> None:
    pl.seed_everything(0)
    net = TinyGAN()
    with torch.no_grad():
        net.generator.net[0].weight[:, -net.generator.noise_dim:] = 0.0  # the noise's input columns
    task = TrajectoryGAN(net)
    results = trainer(limit_val_batches=1).validate(task, loader(length=4, seed=1), verbose=False)
    assert results[0]["val/z_sensitivity"] == 0.0


def test_remedies_are_options_of_the_command_line(tmp_path: Path) -> None:
    from scgan_zoo.cli import cli_main

    base = ["--config", str(REPO / "configs" / "quickstart.yaml"), "--trainer.default_root_dir", str(tmp_path),
            "--trainer.logger", "false", "--trainer.accelerator", "cpu", "--data.root", str(tmp_path / "absent")]
    default = cli_main(base, run=False).model
    assert default.hparams.diversity_loss_weight == 0.0 and default.hparams.diversity_clip is None
    assert default.model.critic_packing == 1 and default.gradient_penalty_fn is losses.gradient_penalty
    cli = cli_main([*base, "--model.init_args.diversity_loss_weight", "2.5", "--model.init_args.diversity_clip", "0.5",
                    "--model.init_args.model.init_args.critic_packing", "2"], run=False)
    assert (cli.model.hparams.diversity_loss_weight, cli.model.hparams.diversity_clip) == (2.5, 0.5)
    assert cli.model.model.critic.packing == 2
    with pytest.raises(ValueError, match="diversity_clip"):
        TrajectoryGAN(TinyGAN(), diversity_clip=0.0)
    with pytest.raises(ValueError, match="diversity_loss_weight"):
        TrajectoryGAN(TinyGAN(), diversity_loss_weight=-1.0)
