"""`TrajectoryGAN`: the Lightning task that trains SC-GAN, SC-GAN-l2, the GAN baselines and Social-GAN.

WGAN-GP (Gulrajani et al. 2017) with manual optimization and two optimizers.

How batches and steps are counted
---------------------------------
* Every training batch gives exactly **one critic update** on that batch (a fresh real batch per
  critic step, as in Algorithm 1 of the WGAN-GP paper).
* After every ``n_critic``-th critic update, the same batch also gives **one generator update**
  (its scenes condition the generator; its ground truth feeds the variety loss). Batches per
  generator step = ``n_critic``; the phase is kept by the ``critic_steps`` counter, so it carries over
  epoch boundaries and resumes.
* ``trainer.global_step`` counts **generator steps only**: Lightning counts every optimizer step in
  manual optimization (Lightning issue #17958), so the critic's step is taken without that count.
  Hence ``Trainer(max_steps=N)`` stops after N generator updates (``n_critic * N`` batches), and
  ``ModelCheckpoint(every_n_train_steps=...)`` counts generator steps. Batch-based settings
  (``val_check_interval``, ``log_every_n_steps``, the logger's x-axis, ``limit_train_batches``) count
  training batches, i.e. critic steps.
* ``critic_steps`` / ``generator_steps`` are saved in checkpoints and logged every batch
  (``train/critic_steps``, ``train/generator_steps``).

Unobserved ground truth
-----------------------
The adversarial game (critic loss, gradient penalty, generator's adversarial term) is played on the
actors whose 8 future points are all observed (per-sample weight 1, others 0). The variety loss uses
every actor with at least one observed point, averaging its error over the observed points. With a packed
critic (PacGAN, the model's ``critic_packing``) a pack counts when all its rows do (`losses.pack_weight`).

Collapse diagnostics and remedies (not in the paper; off by default)
--------------------------------------------------------------------
``train/critic_grad_norm`` is the mean ``||dD/d traj||`` on the penalty's interpolates;
``train/critic_grad_norm_fake`` the same on the generated trajectories of each generator step (the gradient the
generator gets from the critic), read off that step's own backward pass by tensor hooks
(`losses.score_gradient_norm`), so it costs nothing and changes no computation. ``val/z_sensitivity`` (and
``test/``) is `ZSensitivity` over `Z_SENSITIVITY_SAMPLES` samples per actor from a noise draw of its own, outside
the evaluation samples' random stream: how far the samples move per unit of noise distance (0 = the generator
ignores z). The remedies are options whose defaults are the paper's: DSGAN's diversity-sensitive term
(``diversity_loss_weight``, ``diversity_clip``) and PacGAN's packed critic (the model's ``critic_packing``: the
penalty becomes `losses.packed_gradient_penalty`). With them off, training is bit-identical to the task without
them (``benchmarks/train_hash.py``).

Distributed training
--------------------
Use ``strategy="ddp_find_unused_parameters_true"``. With manual optimization Lightning wraps the
whole module in one ``DistributedDataParallel`` and prepares the reducer before each
``manual_backward``; the critic loss never reaches the generator's parameters (fakes are made under
``no_grad``) and the generator loss never reaches the critic's (toggled off), so plain ``"ddp"``
fails on the unused parameters. ``static_graph`` does not fit either (two backward passes with
different parameter sets per forward, and batches with and without a generator step). The gradient
penalty's inner ``autograd.grad`` is taken w.r.t. the interpolated trajectory only, so it triggers no
gradient reduction; its double-backward goes through the normal ``manual_backward`` and is averaged
across ranks like any other gradient.
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Callable, Iterable
from typing import Any, Literal, NamedTuple

import torch
from lightning.pytorch.cli import OptimizerCallable
from torch import Tensor, nn
from torch.optim import Optimizer

from scgan_zoo.batch import Batch
from scgan_zoo.metrics import ZSensitivity
from scgan_zoo.models.critics import critic_scorer
from scgan_zoo.tasks import losses
from scgan_zoo.tasks.base import STAGES, ForecastTask
from scgan_zoo.tasks.lightning_compat import (
    attached_trainer,
    not_counted_as_global_step,
    progress_bar_leave,
)
from scgan_zoo.tasks.randomness import seeded_rng, step_seed

_COUNTERS_KEY = "trajectory_gan_counters"
Z_SENSITIVITY_SAMPLES = 8
"""Samples per actor of the validation/test ``z_sensitivity`` (28 pairs), drawn with a noise stream of their own."""
_Z_SENSITIVITY_SEED = 1  # the evaluation samples use base seed 0 (`ForecastTask._eval_seed`)
log = logging.getLogger(__name__)


def wgan_gp_adam(params: Iterable[Any]) -> Optimizer:
    """The default optimizer of both networks: Adam, lr 1e-4, betas (0.0, 0.9).

    These are the default values of Algorithm 1 in Gulrajani et al. (2017) (beta1 = 0: no first-moment
    momentum against the critic's fast-moving objective; some of their released models use 0.5). Override in YAML, e.g.
    ``generator_optimizer: {class_path: torch.optim.Adam, init_args: {lr: 1e-4, betas: [0.5, 0.9]}}``.
    """
    return torch.optim.Adam(params, lr=1e-4, betas=(0.0, 0.9))


class GeneratorLosses(NamedTuple):
    """A generator step's loss (`TrajectoryGAN.generator_losses`): the total and its terms (scalars; None for a
    term that is off), and ``fake_grad_norm()``, the mean ``||dD/d fake||`` read off the step's backward pass
    (0 before it)."""

    loss: Tensor
    adversarial: Tensor
    variety: Tensor | None
    diversity: Tensor | None
    fake_grad_norm: Callable[[], Tensor]


class NonFiniteLossError(FloatingPointError):
    """A training loss became NaN or infinite; raised before the optimizer step that would use it."""


class TrajectoryGAN(ForecastTask):
    """WGAN-GP training, evaluation and prediction of a conditional trajectory GAN.

    Args:
        model: an ``nn.Module`` with ``.generator`` (``(batch, num_samples=K, noise=None) -> [B, K, T, 2]``)
            and ``.critic`` (``(batch, traj [B, T, 2]) -> [B]``), or a zoo name for `create_model`.
            A name (or, under LightningCLI, a ``class_path`` config) is stored in the checkpoint, so
            ``TrajectoryGAN.load_from_checkpoint(path)`` rebuilds the model; for a module instance
            given from Python pass ``model=`` to ``load_from_checkpoint`` again.
        model_kwargs: keyword arguments for `create_model` when ``model`` is a name.
        generator_optimizer, critic_optimizer: ``params -> Optimizer`` (default `wgan_gp_adam`).
        n_critic: critic updates (= training batches) per generator update (WGAN-GP's Algorithm 1 uses 5).
        gradient_penalty_weight: lambda of the gradient penalty (WGAN-GP: 10).
        variety_loss_weight: weight of the best-of-K variety loss in the generator loss; 0 (SC-GAN)
            disables it, 10 is SC-GAN-l2.
        variety_samples: K of the variety loss (SC-GAN-l2: 3). The adversarial term then scores sample 0
            of those K (an unbiased draw from the generator; the best sample would not be one).
        variety_loss_form: ``"ade"`` (default: the mean over actors of the best sample's ADE,
            `losses.variety_loss`), ``"sgan"`` (Social-GAN's: the best sample's squared step-displacement
            error, summed over the batch's actors, `losses.sgan_variety_loss`) or ``"sgan_window"`` (Social-GAN's
            per window: the sample best for the window's actors together, summed over the batch's windows,
            `losses.sgan_window_variety_loss`; reads ``Batch.meta["window"]``, for batches of whole windows).
        eval_samples: samples per actor in validation/test (the metrics need >= 20).
        predict_samples: samples per actor returned by `predict_step`.
        adversarial_loss: ``"wasserstein"`` (WGAN-GP, the zoo's default for every GAN) or ``"bce"`` (the
            standard GAN loss on logits with Social-GAN's label noise, `losses.bce_critic_loss`; set
            ``gradient_penalty_weight: 0`` with it, as Social-GAN).
        generator_clip_norm: clip the generator's gradient norm to this before each step (Social-GAN's
            ``clipping_threshold_g``); None = no clipping.
        diversity_loss_weight: weight (DSGAN's lambda) of the diversity-sensitive term `losses.diversity_loss` in
            the generator loss (not in the paper; 0 = the paper's, off): ``-min(d_x / d_z, clip)`` over the pairs
            of the step's samples of each actor (``variety_samples`` of them with the variety loss, else 2; the
            adversarial term still scores sample 0), so that the samples move with z.
        diversity_clip: DSGAN's tau, metres of mean point distance per unit of noise distance (compare
            ``val/z_sensitivity``); None = no clip.
        leaderboard: also score the leaderboards' metrics in validation/test (`ForecastTask.configure_metrics`).
        compile_backend: ``torch.compile`` the generator and the critic's scores with this backend
            (``"inductor"``: torch's default; ``"aot_eager"``: no code generation, for checking); None = eager.
            The gradient penalty runs the eager critic: AOTAutograd does not support the double backward it
            needs. The weights are shared, checkpoints are unchanged.
        init_from: weights to start from, e.g. to fine-tune a zoo model on one's own data (a zoo name or a
            checkpoint file; `ForecastTask`).
    """

    model_parts = ("generator", "critic")

    def __init__(
        self,
        model: nn.Module | str | None = None,
        model_kwargs: dict[str, Any] | None = None,
        generator_optimizer: OptimizerCallable = wgan_gp_adam,
        critic_optimizer: OptimizerCallable = wgan_gp_adam,
        n_critic: int = 3,
        gradient_penalty_weight: float = 10.0,
        variety_loss_weight: float = 0.0,
        variety_samples: int = 3,
        variety_loss_form: Literal["ade", "sgan", "sgan_window"] = "ade",
        eval_samples: int = 20,
        predict_samples: int = 20,
        adversarial_loss: Literal["wasserstein", "bce"] = "wasserstein",
        generator_clip_norm: float | None = None,
        diversity_loss_weight: float = 0.0,
        diversity_clip: float | None = None,
        leaderboard: bool = False,
        compile_backend: str | None = None,
        init_from: str | None = None,
    ) -> None:
        if adversarial_loss not in ("wasserstein", "bce"):
            raise ValueError(f"TrajectoryGAN: adversarial_loss must be 'wasserstein' or 'bce', got {adversarial_loss!r}")
        if variety_loss_form not in losses.VARIETY_LOSSES:
            raise ValueError(f"TrajectoryGAN: variety_loss_form must be one of {sorted(losses.VARIETY_LOSSES)}, "
                             f"got {variety_loss_form!r}")
        if generator_clip_norm is not None and not generator_clip_norm > 0:
            raise ValueError(f"TrajectoryGAN: generator_clip_norm must be > 0 or None, got {generator_clip_norm}")
        if gradient_penalty_weight < 0 or variety_loss_weight < 0 or diversity_loss_weight < 0:
            raise ValueError("TrajectoryGAN: gradient_penalty_weight, variety_loss_weight and diversity_loss_weight "
                             "must be >= 0")
        if diversity_clip is not None and not diversity_clip > 0:
            raise ValueError(f"TrajectoryGAN: diversity_clip must be > 0 or None, got {diversity_clip}")
        # Dropped from the hparams outside LightningCLI: the optimizer callables (load_from_checkpoint then uses
        # the defaults, which only matters for training a loaded module; resuming restores optimizer states).
        super().__init__(model, model_kwargs, init_from=init_from, not_saved=("generator_optimizer", "critic_optimizer"), counts={
            "n_critic": n_critic, "variety_samples": variety_samples, "eval_samples": eval_samples,
            "predict_samples": predict_samples})
        self.automatic_optimization = False
        self.generator_optimizer = generator_optimizer
        self.critic_optimizer = critic_optimizer
        self.critic_steps = 0
        self.generator_steps = 0
        # Base of the per-step seeds: the process seed at construction (`seed_everything` of the
        # config), kept in checkpoints so a resumed run continues the same random stream.
        self.train_seed = torch.initial_seed() % (1 << 62)
        self.configure_losses()
        self.z_sensitivity = nn.ModuleDict({s: ZSensitivity() for s in STAGES})  # no checkpointed state

    # ------------------------------------------------------------------ hooks
    def completed_steps(self) -> int:
        """Generator steps (the critic's are not counted)."""
        return self.generator_steps

    def configure_losses(self) -> None:
        """The loss functions (override to change the adversarial objective; the gradient penalty's must
        take ``return_norm=True`` and then return ``(penalty, mean gradient norm)``, as `losses.gradient_penalty`;
        with a packed critic it is `losses.packed_gradient_penalty`)."""
        bce = self.hparams.get("adversarial_loss", "wasserstein") == "bce"
        self.critic_loss_fn = losses.bce_critic_loss if bce else losses.critic_loss
        packing = self._critic_packing()
        self.gradient_penalty_fn = (losses.gradient_penalty if packing == 1
                                    else functools.partial(losses.packed_gradient_penalty, packing=packing))
        self.generator_loss_fn = losses.bce_generator_loss if bce else losses.generator_loss
        self.variety_loss_fn = losses.VARIETY_LOSSES[self.hparams.get("variety_loss_form", "ade")]

    def configure_callbacks(self) -> list[Any]:
        """Swap Lightning's default progress bar for one that knows a generator step is ``n_critic`` batches."""
        from lightning.pytorch.callbacks import TQDMProgressBar

        from scgan_zoo.tasks.progress import GANProgressBar

        trainer = attached_trainer(self)
        bar = trainer.progress_bar_callback if trainer is not None else None
        if type(bar) is TQDMProgressBar:
            return [GANProgressBar(refresh_rate=bar.refresh_rate, leave=progress_bar_leave(bar))]
        return []

    def configure_optimizers(self) -> list[Optimizer]:
        """``[generator optimizer, critic optimizer]``."""
        return [
            self.generator_optimizer(self.model.generator.parameters()),
            self.critic_optimizer(self.model.critic.parameters()),
        ]

    # --------------------------------------------------------------- training
    def training_step(self, batch: Batch, batch_idx: int) -> None:
        """One critic update; plus one generator update after every ``n_critic``-th critic update."""
        self._check_geometry(batch)
        generator_opt, critic_opt = self.optimizers()
        # This step's random numbers depend only on (seed, rank, critic step): resumption is exact.
        with seeded_rng(self.device, step_seed(self.train_seed, self.global_rank, self.critic_steps)):
            self.critic_step(batch, critic_opt)
            if self.critic_steps % self.hparams.n_critic == 0:
                self.generator_step(batch, generator_opt)
        self._broadcast_buffers()
        B = len(batch)
        self.log("train/critic_steps", float(self.critic_steps), on_step=True, on_epoch=False, batch_size=B)
        self.log("train/generator_steps", float(self.generator_steps), on_step=True, on_epoch=False, batch_size=B)

    def critic_step(self, batch: Batch, optimizer: Any) -> Tensor:
        """Minimise ``E[D(fake)] - E[D(real)] + lambda * GP`` on one batch; returns the (detached) loss."""
        real, weight = self._real_futures(batch)
        generator, _ = self._networks()
        with torch.no_grad():
            fake = generator(batch, num_samples=1)[:, 0]
        self.toggle_optimizer(optimizer)
        try:
            loss, wasserstein, penalty, grad_norm = self.critic_losses(batch, real, fake, weight)
            self._check_finite("critic loss", loss)
            optimizer.zero_grad()
            self.manual_backward(loss)
            with not_counted_as_global_step(optimizer):
                optimizer.step()
        finally:
            self.untoggle_optimizer(optimizer)
        self.critic_steps += 1
        B = real.shape[0]
        self.log("train/critic_loss", loss.detach(), on_step=True, on_epoch=True, batch_size=B, sync_dist=True)
        # WGAN-GP: the critic's estimate of the Wasserstein distance; BCE: the discriminator's cross-entropy
        name = "train/wasserstein" if self.hparams.get("adversarial_loss", "wasserstein") == "wasserstein" else "train/critic_bce"
        value = -wasserstein if name == "train/wasserstein" else wasserstein
        self.log(name, value.detach(), on_step=True, on_epoch=True, batch_size=B, sync_dist=True)
        self.log("train/gradient_penalty", penalty.detach(), on_step=True, on_epoch=True, batch_size=B, sync_dist=True)
        # mean ||dD/d traj|| on the penalty's interpolates: how much the critic's score says about the trajectory
        self.log("train/critic_grad_norm", grad_norm.detach(), on_step=True, on_epoch=True, batch_size=B, sync_dist=True)
        return loss.detach()

    def critic_losses(self, batch: Batch, real: Tensor, fake: Tensor, weight: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """``(loss, adversarial term, gradient penalty, mean gradient norm)`` of a critic step on ``batch`` with
        ground truth ``real`` and generated ``fake`` ``[B, T, 2]`` and adversarial weights ``[B]``.

        The eager critic scores through `critic_scorer`: what depends only on the batch (the scene's and the
        past states' terms of the critic's first layers, a scene CNN) is computed once for the real, the fake
        and the interpolated trajectories. A packed critic (PacGAN) has no such split and the scorer calls it
        per set, so its packs hold rows of one kind. A compiled critic (``compile_backend``) is called per set;
        the gradient penalty then runs the eager one (double backward)."""
        lam = self.hparams.gradient_penalty_weight
        _, critic = self._networks()
        if critic is self.model.critic:
            score = critic_scorer(critic, batch)
            real_scores, fake_scores = score(real), score(fake)  # one call on both sets measured no faster
        else:
            real_scores, fake_scores = critic(batch, real), critic(batch, fake)
            score = lambda traj: self.model.critic(batch, traj)  # noqa: E731
        wasserstein = self.critic_loss_fn(real_scores, fake_scores, weight)
        if lam > 0:
            penalty, grad_norm = self.gradient_penalty_fn(score, real, fake, weight, return_norm=True)
        else:
            penalty = grad_norm = torch.zeros_like(wasserstein)
        return wasserstein + lam * penalty, wasserstein, penalty, grad_norm

    def generator_losses(self, batch: Batch) -> GeneratorLosses:
        """The generator step's loss and its terms on ``batch`` (`GeneratorLosses`); the critic scores the fake
        trajectories by one call, with hooks on them for ``train/critic_grad_norm_fake`` (read after the backward
        pass through `GeneratorLosses.fake_grad_norm`)."""
        _, weight = self._real_futures(batch)
        use_variety = self.hparams.variety_loss_weight > 0
        generator, critic = self._networks()
        k = self.hparams.variety_samples if use_variety else 1
        samples, noise = self._generator_samples(generator, batch, k)
        fake = samples[:, 0]
        fake_scores = critic(batch, fake)
        fake_norm = self._watch_fake_gradient(fake, fake_scores)
        adversarial = self.generator_loss_fn(fake_scores, weight)
        loss, variety, diversity = adversarial, None, None
        if use_variety:
            windows = ({"windows": batch.window_index(by="TrajectoryGAN(variety_loss_form='sgan_window')")}
                       if self.hparams.get("variety_loss_form") == "sgan_window" else {})
            variety, _ = self.variety_loss_fn(samples if samples.shape[1] == k else samples[:, :k], batch.future,
                                              batch.future_valid, **windows)
            loss = loss + self.hparams.variety_loss_weight * variety
        if noise is not None:
            diversity = losses.diversity_loss(samples, noise, self.hparams.get("diversity_clip"))
            loss = loss + self.hparams.diversity_loss_weight * diversity
        return GeneratorLosses(loss, adversarial, variety, diversity, fake_norm)

    def generator_step(self, batch: Batch, optimizer: Any) -> Tensor:
        """Minimise ``-E[D(fake)] (+ variety_loss_weight * variety loss + diversity_loss_weight * diversity
        loss)``; returns the (detached) loss."""
        self.toggle_optimizer(optimizer)
        try:
            loss, adversarial, variety, diversity, fake_norm = self.generator_losses(batch)
            self._check_finite("generator loss", loss)
            optimizer.zero_grad()
            self.manual_backward(loss)
            if self.hparams.get("generator_clip_norm") is not None:
                self.clip_gradients(optimizer, gradient_clip_val=self.hparams.generator_clip_norm,
                                    gradient_clip_algorithm="norm")
            optimizer.step()
        finally:
            self.untoggle_optimizer(optimizer)
        self.generator_steps += 1
        B = len(batch)
        self.log("train/generator_loss", loss.detach(), on_step=True, on_epoch=True, batch_size=B, sync_dist=True)
        self.log("train/generator_adversarial", adversarial.detach(), on_step=True, on_epoch=True, batch_size=B, sync_dist=True)
        if variety is not None:
            self.log("train/variety_loss", variety.detach(), on_step=True, on_epoch=True, batch_size=B, sync_dist=True)
        if diversity is not None:
            self.log("train/diversity_loss", diversity.detach(), on_step=True, on_epoch=True, batch_size=B, sync_dist=True)
        self.log("train/critic_grad_norm_fake", fake_norm(), on_step=True, on_epoch=True, batch_size=B, sync_dist=True)
        return loss.detach()

    # ------------------------------------------------ collapse remedies and diagnostics
    def _generator_samples(self, generator: Any, batch: Batch, k: int) -> tuple[Tensor, Tensor | None]:
        """The generator step's samples ``[B, K, T, 2]`` and, with the diversity term on, their noise
        ``[B, K, Z]`` (then K = max(k, 2), drawn here so the term can read it; else None and K = k, drawn by the
        generator as the paper's training does)."""
        if not self.hparams.get("diversity_loss_weight", 0.0) > 0:
            return generator(batch, num_samples=k), None
        noise_dim = int(getattr(self.model.generator, "noise_dim", 0))
        if noise_dim < 1:
            raise ValueError("TrajectoryGAN: diversity_loss_weight > 0 needs a generator with noise (noise_dim >= 1)")
        noise = torch.randn(len(batch), max(k, 2), noise_dim, device=self.device)
        return generator(batch, noise=noise), noise

    def _watch_fake_gradient(self, fake: Tensor, scores: Tensor) -> Callable[[], Tensor]:
        """Hooks on the generator step's critic input ``fake [B, T, 2]`` and its scores ``[B]`` that keep their
        gradients during that step's backward (a hook returning None changes nothing); returns a function giving,
        after it, the mean ``||dD/d fake||`` over the rows (packs) the loss read (`losses.score_gradient_norm`;
        0 before a backward or when no row counted). The variety and diversity terms read ``samples``, not
        ``fake``, so the gradient reaching ``fake`` is the critic's alone."""
        grads: dict[str, Tensor] = {}
        if fake.requires_grad and scores.requires_grad:
            fake.register_hook(lambda g: grads.__setitem__("fake", g.detach()))
            scores.register_hook(lambda g: grads.__setitem__("scores", g.detach()))

        def mean_norm() -> Tensor:
            if len(grads) < 2:
                return torch.zeros((), device=fake.device)
            norm = losses.score_gradient_norm(grads["fake"], grads["scores"], self._critic_packing())
            return torch.nan_to_num(torch.nanmean(norm), nan=0.0)  # no host sync: NaN = a row the loss ignored

        return mean_norm

    def log_evaluation_extras(self, batch: Batch, stage: str) -> None:
        """``<stage>/z_sensitivity``: `ZSensitivity` of `Z_SENSITIVITY_SAMPLES` samples per actor from a noise draw
        of their own (under its own seed, so neither the evaluation samples' stream nor the global one moves);
        not for a deterministic generator (``noise_dim`` 0)."""
        noise_dim = int(getattr(self.model.generator, "noise_dim", 0))
        if noise_dim < 1:
            return
        with seeded_rng(self.device, step_seed(_Z_SENSITIVITY_SEED, self.global_rank, 0)):
            noise = torch.randn(len(batch), Z_SENSITIVITY_SAMPLES, noise_dim, device=self.device)
        samples = self.model.generator(batch, noise=noise)
        metric = self.z_sensitivity[stage]
        metric.update(samples, noise)
        self.log(f"{stage}/z_sensitivity", metric, on_step=False, on_epoch=True, batch_size=samples.shape[0])

    def _critic_packing(self) -> int:
        """Rows the critic scores jointly (PacGAN; the critic's ``packing``, 1 without one)."""
        return int(getattr(self.model.critic, "packing", 1))

    def _broadcast_buffers(self) -> None:
        """Give every rank rank 0's buffers (BatchNorm running statistics) after each step, as DDP's
        ``broadcast_buffers`` does for modules called through it: the steps call the generator and critic
        directly, so each rank's statistics would otherwise drift apart (and evaluation, which uses them,
        with it)."""
        if self.trainer.world_size <= 1 or not torch.distributed.is_initialized():
            return
        for buf in self.model.buffers():
            torch.distributed.broadcast(buf, src=0)

    def _networks(self) -> tuple[Any, Any]:
        """The generator and critic the training steps call: the modules, or their ``torch.compile`` wrappers
        (built once; kept out of the module tree, so state dicts and checkpoints do not change)."""
        compiled = self.__dict__.get("_compiled_networks")
        if compiled is None:
            backend = self.hparams.get("compile_backend")
            g, c = self.model.generator, self.model.critic
            compiled = (g, c) if backend is None else (torch.compile(g, backend=backend), torch.compile(c, backend=backend))
            self.__dict__["_compiled_networks"] = compiled
        return compiled

    def _real_futures(self, batch: Batch) -> tuple[Tensor, Tensor]:
        """Ground truth ``[B, T, 2]`` (unobserved points zeroed) and the adversarial weight ``[B]`` (per pack with
        a packed critic, `losses.pack_weight`)."""
        future, valid = batch.require("future", "future_valid", by="TrajectoryGAN training")
        real = torch.where(valid[..., None], future, torch.zeros_like(future))
        weight = valid.all(dim=-1).to(real.dtype)
        packing = self._critic_packing()
        return real, weight if packing == 1 else losses.pack_weight(weight, packing)

    def _check_finite(self, name: str, loss: Tensor) -> None:
        finite = bool(torch.isfinite(loss).all())
        trainer = attached_trainer(self)
        if trainer is not None:  # every rank must agree, or the others would hang in the next collective
            finite = trainer.strategy.reduce_boolean_decision(finite, all=True)
        if finite:
            return
        last = ""
        if trainer is not None and trainer.checkpoint_callback is not None:
            path = getattr(trainer.checkpoint_callback, "last_model_path", "") or getattr(
                trainer.checkpoint_callback, "best_model_path", ""
            )
            last = f" ({path})" if path else ""
        raise NonFiniteLossError(
            f"TrajectoryGAN: the {name} is {loss.detach().item()} (on some rank) at generator step "
            f"{self.generator_steps}, critic step {self.critic_steps}; training stopped before the optimizer "
            f"step, so no checkpoint of this state is written and the last good checkpoint is kept{last}."
        )

    # ------------------------------------------------------------- checkpoint
    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        checkpoint[_COUNTERS_KEY] = {"critic_steps": self.critic_steps, "generator_steps": self.generator_steps,
                                     "train_seed": self.train_seed}

    def on_load_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        counters = checkpoint.get(_COUNTERS_KEY, {})
        self.critic_steps = int(counters.get("critic_steps", 0))
        self.generator_steps = int(counters.get("generator_steps", 0))
        self.train_seed = int(counters.get("train_seed", self.train_seed))

