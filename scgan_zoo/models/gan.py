"""GAN models of the zoo: a generator and a critic in one container, and their registered names.

All GAN entries share the SC-GAN generator (`TrajectoryGenerator`); only the critic differs:

===========================  ======================================================================
name                         critic
===========================  ======================================================================
``scgan``                    `SceneCompliantCritic`: scene + T occupancy grids + tiled states, DCGAN
``scgan_1channel``           same, the T grids max-aggregated into one channel
``scgan_mnet``               same input, the timm (MobileNet) backbone instead of the DCGAN stack
``scgan_no_scene``           same, without the scene raster channels
``gan_no_scene``             `TrajectoryCritic`: MLP over past states + trajectory
``gan_concat_scene``         same + a CNN feature vector of the scene (Social-BiGAT style)
``gan_lstm_no_scene``        LSTM over past + future trajectory (Sophie / MATF style)
``gan_lstm_concat_scene``    same + the scene feature vector
===========================  ======================================================================

SC-GAN-l2 is ``scgan`` with an extra L2 loss in training (a task option, not a model).
Paper defaults: 300 x 300 raster at 0.2 m/px, origin (50, 150), sigma 2 m, ``mobilenetv2_100``.
The zoo classes take flat, explicitly typed arguments so LightningCLI's ``--print_config`` lists them.
"""

from __future__ import annotations

from typing import Any, Literal

import torch
from torch import nn

from scgan_zoo.batch import Batch
from scgan_zoo.geometry import RasterGeometry
from scgan_zoo.models.backbones import Norm2d
from scgan_zoo.models.critics import SceneCompliantCritic, TrajectoryCritic
from scgan_zoo.models.generator import NoiseInjection, OutputKind, TrajectoryGenerator
from scgan_zoo.models.registry import PretrainedCfg, register_model, register_pretrained
from scgan_zoo.schema import PAPER_LAYOUT, TimeLayout

BaselineCriticType = Literal["no_scene", "concat_scene", "lstm_no_scene", "lstm_concat_scene"]


PAPER_RASTER = RasterGeometry(300, 300, 0.2, (50.0, 150.0))
"""The paper's per-actor raster: 300 x 300 px at 0.2 m/px, the actor 50 rows above the bottom, centred."""


def raster_geometry(
    height: int | None, width: int | None, resolution: float | None, origin: tuple[float, float] | None
) -> RasterGeometry:
    """The models' raster geometry from their arguments; None entries take the paper's (`PAPER_RASTER`)."""
    p = PAPER_RASTER
    return RasterGeometry(
        p.height if height is None else height, p.width if width is None else width,
        p.resolution if resolution is None else resolution, p.origin if origin is None else tuple(origin),
    )


class GANModel(nn.Module):
    """A conditional GAN: ``generator(batch, num_samples, noise) -> [B, K, T, 2]`` and
    ``critic(batch, traj [B, T, 2]) -> [B]``.

    Calling the model (or `sample`) runs the generator.
    """

    def __init__(self, generator: nn.Module, critic: nn.Module) -> None:
        super().__init__()
        self.generator = generator
        self.critic = critic

    @property
    def noise_dim(self) -> int:
        return self.generator.noise_dim

    @property
    def future_steps(self) -> int:
        return self.generator.future_steps

    @property
    def critic_packing(self) -> int:
        """Rows the critic scores jointly (PacGAN, `scgan_zoo.models.packing`; 1 = each row alone)."""
        return int(getattr(self.critic, "packing", 1))

    def forward(self, batch: Batch, num_samples: int = 1, noise: torch.Tensor | None = None) -> torch.Tensor:
        """``[B, K, T, 2]`` trajectories from the generator (see `TrajectoryGenerator.forward`)."""
        return self.generator(batch, num_samples=num_samples, noise=noise)

    def sample(self, batch: Batch, num_samples: int = 1) -> torch.Tensor:
        return self.generator(batch, num_samples=num_samples)


def _generator(
    noise_dim: int,
    backbone: str,
    history_hidden: tuple[int, ...],
    decoder_hidden: tuple[int, ...],
    raster_channels: int,
    output: OutputKind,
    noise_injection: NoiseInjection,
    layout: TimeLayout,
) -> TrajectoryGenerator:
    return TrajectoryGenerator(
        history_steps=layout.history_steps,
        history_dt=layout.history_dt,
        future_steps=layout.future_steps,
        future_dt=layout.future_dt,
        backbone=backbone,
        noise_dim=noise_dim,
        history_hidden=history_hidden,
        decoder_hidden=decoder_hidden,
        in_chans=raster_channels,
        output=output,
        noise_injection=noise_injection,
    )


class SCGAN(GANModel):
    """SC-GAN: the shared generator + `SceneCompliantCritic` (and its ablations via ``critic_*``).

    Args:
        height, width, resolution, origin: the scene raster's `RasterGeometry` (pixels, m/px,
            (rows behind, columns left of) the actor); must match the data. None: the data's (the command
            line fills it in from the data section or the dataset's manifest), else the paper's
            (300 x 300 at 0.2 m/px, origin (50, 150)).
        sigma: rasterizer Gaussian standard deviation (m).
        noise_dim: generator noise size (0 = deterministic).
        backbone: generator's timm scene encoder.
        generator_history_hidden, generator_decoder_hidden: generator MLP sizes.
        generator_output: ``"cv_residual"`` (default, not in the paper) or ``"absolute"``; see
            `TrajectoryGenerator`.
        generator_noise_injection: ``"every_layer"`` (default, not in the paper) or ``"input"``.
        critic_occupancy: ``"per_step"`` (T grids) or ``"max"`` (one max-aggregated grid).
        critic_use_scene: stack the scene raster with the occupancy grids.
        critic_encoder: ``"dcgan"`` stack or ``"mobilenet"`` (timm ``critic_backbone``).
        critic_base_channels, critic_num_blocks, critic_norm: DCGAN stack.
        critic_state_channels: channels of the tiled past-state embedding.
        critic_head: ``"full"`` (a convolution over the whole last feature map, DCGAN's; default) or
            ``"pool"`` (global average pooling + linear).
        critic_future_stride: the critic rasterizes every n-th future point, ending at the last (1 = every
            point, the paper's; e.g. 10 for the AV2 benchmark's 60 points at 10 Hz: the 1 Hz points). Must
            divide the layout's future steps.
        critic_packing: PacGAN packing (not in the paper; 1 = the paper's, off): the critic scores ``m`` rows of
            a batch jointly, their input stacks and state embeddings concatenated along the channels
            (`SceneCompliantCritic`'s ``packing``); the gradient penalty is then taken per pack.
        raster_channels: scene raster channels.
        time_layout: the data's `TimeLayout` (None: the data's via the command line, else the paper's);
            the critic sees ``future_steps / critic_future_stride`` points (one channel each with
            ``critic_occupancy="per_step"``).
    """

    def __init__(
        self,
        height: int | None = None,
        width: int | None = None,
        resolution: float | None = None,
        origin: tuple[float, float] | None = None,
        sigma: float = 2.0,
        noise_dim: int = 32,
        backbone: str = "mobilenetv2_100",
        generator_history_hidden: tuple[int, ...] = (64, 64),
        generator_decoder_hidden: tuple[int, ...] = (512, 256),
        generator_output: OutputKind = "cv_residual",
        generator_noise_injection: NoiseInjection = "every_layer",
        critic_occupancy: Literal["per_step", "max"] = "per_step",
        critic_use_scene: bool = True,
        critic_encoder: Literal["dcgan", "mobilenet"] = "dcgan",
        critic_backbone: str = "mobilenetv2_100",
        critic_base_channels: int = 32,
        critic_num_blocks: int = 5,
        critic_norm: Norm2d = "layer",
        critic_state_channels: int = 16,
        critic_head: Literal["full", "pool"] = "full",
        critic_future_stride: int = 1,
        critic_packing: int = 1,
        raster_channels: int = 3,
        time_layout: TimeLayout | None = None,
    ) -> None:
        geometry = raster_geometry(height, width, resolution, origin)
        layout = time_layout or PAPER_LAYOUT
        super().__init__(
            generator=_generator(noise_dim, backbone, generator_history_hidden, generator_decoder_hidden, raster_channels,
                                 generator_output, generator_noise_injection, layout),
            critic=SceneCompliantCritic(
                geometry=geometry,
                sigma=sigma,
                occupancy=critic_occupancy,
                use_scene=critic_use_scene,
                encoder=critic_encoder,
                base_channels=critic_base_channels,
                num_blocks=critic_num_blocks,
                norm=critic_norm,
                state_channels=critic_state_channels,
                backbone=critic_backbone,
                raster_channels=raster_channels,
                head=critic_head,
                history_steps=layout.history_steps,
                future_steps=layout.future_steps,
                future_stride=critic_future_stride,
                packing=critic_packing,
            ),
        )
        self.geometry = geometry
        self.time_layout = layout


class BaselineGAN(GANModel):
    """The GAN baselines: the shared SC-GAN generator + a `TrajectoryCritic`.

    Args:
        critic_type: ``"no_scene"`` (MLP), ``"concat_scene"`` (MLP + scene CNN vector),
            ``"lstm_no_scene"`` (LSTM), ``"lstm_concat_scene"`` (LSTM + scene CNN vector).
        height, width, resolution, origin: the scene raster's `RasterGeometry` (as `SCGAN`, None = the
            data's or the paper's; the scene CNN's full-map head is sized by it); must match the data.
        noise_dim, backbone, generator_history_hidden, generator_decoder_hidden, generator_output,
            generator_noise_injection: generator (as `SCGAN`).
        critic_hidden: MLP trajectory-encoder sizes (``*_no_scene``/``concat_scene``).
        critic_lstm_hidden: LSTM hidden size (``lstm_*``).
        critic_head_hidden: hidden sizes of the scoring head.
        critic_scene_encoder: ``"dcgan"`` or a timm backbone name (``*concat_scene``).
        critic_scene_base_channels, critic_scene_num_blocks, critic_norm: the DCGAN scene encoder.
        critic_scene_head: ``"full"`` (default) or ``"pool"``, as `SCGAN`'s ``critic_head``.
        critic_packing: PacGAN packing (not in the paper; 1 = off), as `SCGAN`'s (`TrajectoryCritic`'s ``packing``).
        raster_channels: scene raster channels.
        time_layout: the data's `TimeLayout`, as `SCGAN`'s.
    """

    def __init__(
        self,
        critic_type: BaselineCriticType = "no_scene",
        height: int | None = None,
        width: int | None = None,
        resolution: float | None = None,
        origin: tuple[float, float] | None = None,
        noise_dim: int = 32,
        backbone: str = "mobilenetv2_100",
        generator_history_hidden: tuple[int, ...] = (64, 64),
        generator_decoder_hidden: tuple[int, ...] = (512, 256),
        generator_output: OutputKind = "cv_residual",
        generator_noise_injection: NoiseInjection = "every_layer",
        critic_hidden: tuple[int, ...] = (256, 256),
        critic_lstm_hidden: int = 128,
        critic_head_hidden: tuple[int, ...] = (128,),
        critic_scene_encoder: str = "dcgan",
        critic_scene_base_channels: int = 16,
        critic_scene_num_blocks: int = 5,
        critic_norm: Norm2d = "layer",
        critic_scene_head: Literal["full", "pool"] = "full",
        critic_packing: int = 1,
        raster_channels: int = 3,
        time_layout: TimeLayout | None = None,
    ) -> None:
        kinds = ("no_scene", "concat_scene", "lstm_no_scene", "lstm_concat_scene")
        if critic_type not in kinds:
            raise ValueError(f"BaselineGAN: critic_type must be one of {kinds}, got {critic_type!r}")
        geometry = raster_geometry(height, width, resolution, origin)
        layout = time_layout or PAPER_LAYOUT
        super().__init__(
            generator=_generator(noise_dim, backbone, generator_history_hidden, generator_decoder_hidden, raster_channels,
                                 generator_output, generator_noise_injection, layout),
            critic=TrajectoryCritic(
                trajectory_encoder="lstm" if critic_type.startswith("lstm_") else "mlp",
                use_scene=critic_type.endswith("concat_scene"),
                hidden=critic_hidden,
                lstm_hidden=critic_lstm_hidden,
                head_hidden=critic_head_hidden,
                scene_encoder=critic_scene_encoder,
                scene_base_channels=critic_scene_base_channels,
                scene_num_blocks=critic_scene_num_blocks,
                norm=critic_norm,
                raster_channels=raster_channels,
                geometry=geometry,
                scene_head=critic_scene_head,
                history_steps=layout.history_steps,
                future_steps=layout.future_steps,
                packing=critic_packing,
            ),
        )
        self.critic_type = critic_type
        self.geometry = geometry
        self.time_layout = layout


# ---------------------------------------------------------------------- zoo names
# The entries' small variants (`scgan_zoo.models.registry.tiny_args`): narrow networks, each entry's critic choice.
_TINY_GENERATOR = {"noise_dim": 4, "backbone": "mobilenetv3_small_050", "generator_history_hidden": [16],
                   "generator_decoder_hidden": [32]}
SCGAN_TINY = {**_TINY_GENERATOR, "critic_backbone": "mobilenetv3_small_050", "critic_base_channels": 4,
              "critic_num_blocks": 3, "critic_state_channels": 4}
BASELINE_TINY = {**_TINY_GENERATOR, "critic_hidden": [16], "critic_lstm_hidden": 8, "critic_head_hidden": [8],
                 "critic_scene_base_channels": 4, "critic_scene_num_blocks": 3}


@register_model(tiny=SCGAN_TINY)
def scgan(**kwargs: Any) -> SCGAN:
    """SC-GAN (paper): per-step occupancy grids + scene + states, DCGAN critic."""
    return SCGAN(**kwargs)


_NOT_IN_PAPER = ("Trained with the zoo's defaults that are not in the paper (input scales, full-map critic head, "
                 "constant-velocity residual output, noise at every decoder layer; see the model card).")


def _synthetic_2000steps(config: str, seed: int, what: str, *, compare: str = "", **fields: Any) -> PretrainedCfg:
    """A checkpoint of the 2000-step synthetic tables (`benchmarks/results/synthetic_2000steps`): the data,
    the command, the run record and the seed selection they share. ``what`` opens the notes, ``compare``
    follows the selection; ``fields`` holds the entry's own name, file, hash and test metrics (test split,
    5 scenes, 434 samples, 20 samples per actor, measured with the file by paper_tables --export-best)."""
    notes = (f"{what}: the best of its 3 seeds on the validation l2 mean@3 avg (seed {seed}, Adam 5e-4 / 5e-4 "
             f"from the learning-rate search, betas 0.5 / 0.9){compare}. Expects 64 x 64 rasters at 1 m/px; not a "
             "paper-size model. " + _NOT_IN_PAPER)
    return PretrainedCfg(
        task="scgan_zoo.tasks.TrajectoryGAN",
        trained_on="the built-in synthetic world of benchmarks/results/synthetic_2000steps (48 scenes, seed 0, "
                   "64 x 64 raster at 1 m/px; 3545 training samples), 2-core CPU, one thread",
        config=f"configs/models/{config}.yaml + configs/data/synthetic.yaml with benchmarks/paper_tables.py "
               f"--cpu-networks --steps 2000 --batch-size 32 (its run record: "
               f"benchmarks/results/synthetic_2000steps/runs/{config}.seed{seed}.json)",
        generator_steps=2000,
        notes=notes,
        **fields,
    )


# Its pretrained checkpoints, with the metrics measured with each file (see the model card,
# scgan_zoo/models/README.md, for how each was trained).
register_pretrained(PretrainedCfg(
    name="scgan.quickstart_l2_synth",
    sha256="b2142ba5907b70fdf0da58d66c41fd7e60d6a1a7381b7ddd003296f22c3b4844",
    task="scgan_zoo.tasks.TrajectoryGAN",
    trained_on="the built-in synthetic world as configs/quickstart.yaml writes it (36 scenes, seed 0; "
               "64 x 64 raster at 1 m/px), 2-core CPU, one thread",
    config="configs/quickstart.yaml with --trainer.max_steps 450 --data.num_workers 0",
    generator_steps=450,
    # test split (4 scenes, 435 samples), 20 samples per actor, measured with this file
    # (`python -m scgan_zoo test --config configs/quickstart.yaml --ckpt_path <file> --data.num_workers 0`)
    metrics={
        "l2_mean3_avg": 1.827, "l2_mean3_final": 4.510, "ord_mean3_avg": 0.077, "ord_mean3_final": 0.311,
        "orfp_mean3_avg": 5.90, "orfp_mean3_final": 18.70, "l2_min3_avg": 1.406, "l2_min3_final": 3.371,
        "l2_min20_avg": 1.071, "l2_min20_final": 2.419, "spread20_final": 1.583, "min20_over_mean3": 0.586,
    },
    notes="A small SC-GAN-l2 (variety loss 10, K 3) for trying the API on CPU, not a paper-size model: "
          "it expects the quickstart's 64 x 64 rasters at 1 m/px. " + _NOT_IN_PAPER,
))

register_pretrained(_synthetic_2000steps(
    "scgan", 1, "SC-GAN (no variety loss) at the CPU size of the 2000-step Table I",
    name="scgan.synthetic_2000steps",
    sha256="e35386e453c0712a2ecf0732d596a3abfa971c7d687db02d0dd3f2e84af9f38e",
    metrics={
        "l2_mean3_avg": 1.741, "l2_mean3_final": 4.181, "ord_mean3_avg": 0.080, "ord_mean3_final": 0.303,
        "orfp_mean3_avg": 5.92, "orfp_mean3_final": 17.74, "l2_min3_avg": 1.648, "l2_min3_final": 3.972,
        "l2_min20_avg": 1.534, "l2_min20_final": 3.728, "spread20_final": 0.261, "min20_over_mean3": 0.882,
    },
))

register_pretrained(_synthetic_2000steps(
    "scgan_l2", 1, "SC-GAN-l2 (variety loss 10, best of 3) at the CPU size of the 2000-step Table II",
    name="scgan.l2_synthetic_2000steps",
    sha256="f789a005ec1d31d35eb2ebb55780a3b9da159ed17b58d64235db1ac2d5034268",
    metrics={
        "l2_mean3_avg": 1.642, "l2_mean3_final": 4.036, "ord_mean3_avg": 0.083, "ord_mean3_final": 0.325,
        "orfp_mean3_avg": 6.46, "orfp_mean3_final": 18.89, "l2_min3_avg": 1.315, "l2_min3_final": 3.201,
        "l2_min20_avg": 1.007, "l2_min20_final": 2.384, "spread20_final": 1.013, "min20_over_mean3": 0.613,
    },
))


register_pretrained(PretrainedCfg(
    name="scgan.l2_synthetic_world3",
    sha256="9e56c19bf5ed6a764371d6a0a3d937316e0e9811302ab5ba039415e84f69e211",
    task="scgan_zoo.tasks.TrajectoryGAN",
    trained_on="the built-in synthetic world, version 3 (red lights, lane changes, yielding, bent and angled roads; "
               "benchmarks/synthetic_tables.yaml: 203 scenes, seed 0, every 10th step; 3555 training samples of 38 "
               "scenes, val 5 scenes, test 160 scenes / 14945 samples), 64 x 64 raster at 1 m/px, 2-core CPU, one thread",
    config="configs/models/scgan_l2.yaml + benchmarks/synthetic_tables.yaml with benchmarks/paper_tables.py "
           "--cpu-networks --steps 2000 --batch-size 32 (its run record: "
           "benchmarks/results/synthetic_tables_2000steps/runs/scgan_l2.seed0.json)",
    generator_steps=2000,
    # test split (160 scenes, 14945 samples), 20 samples per actor, measured with this file by paper_tables --export-best
    metrics={
        "l2_mean3_avg": 1.709, "l2_mean3_final": 4.292, "ord_mean3_avg": 0.077, "ord_mean3_final": 0.287,
        "orfp_mean3_avg": 5.41, "orfp_mean3_final": 16.21, "l2_min3_avg": 1.348, "l2_min3_final": 3.324,
        "l2_min20_avg": 1.020, "l2_min20_final": 2.408, "spread20_final": 1.215, "min20_over_mean3": 0.597,
        "oracle_coverage20": 0.582, "oracle_precision20": 0.394,
    },
    notes="SC-GAN-l2 (variety loss 10, best of 3) at the CPU size of the 2000-step tables, trained on synthetic world "
          "version 3 (the world's defaults since it; the other synthetic checkpoints saw version 1): seed 0, Adam "
          "5e-4 / 5e-4 from the learning-rate search on validation, betas 0.5 / 0.9; the first run of issue 24's "
          "re-run protocol. Expects 64 x 64 rasters at 1 m/px; not a paper-size model. " + _NOT_IN_PAPER,
))

def _av2_sample_finetuned(pretrained: str, record: str, what: str, **fields: Any) -> PretrainedCfg:
    """An Argoverse 2 checkpoint of `benchmarks.transfer` fold 0: ``pretrained`` fine-tuned on scenario 0a1e6f0a of
    the shared sample, selected on 7fab2350; ``record`` its run record, ``what`` opens the notes; ``fields`` holds
    the entry's own name, hash and test metrics (the held-out scenario adcf7d18, 698 samples, 20 samples per actor,
    measured with the file as `tests/test_zoo.py` does; constant velocity there: l2 min@20 2.558 m, ORFP 8.74 %,
    min@6 ADE / FDE 2.558 / 6.021 m)."""
    return PretrainedCfg(
        task="scgan_zoo.tasks.TrajectoryGAN",
        trained_on=f"{pretrained} fine-tuned on real Argoverse 2 data: scenario 0a1e6f0a of the shared three-scenario "
                   "sample (268 samples; Argoverse 2 is CC BY-NC-SA 4.0, so are weights trained on it), selected on "
                   "scenario 7fab2350; 64 x 64 raster at 1 m/px, origin (10, 32); the paper's time layout (0.4 s of "
                   "history at 10 Hz, 8 points at 2 Hz to 4 s); 2-core CPU, one thread",
        config=f"benchmarks/transfer.py --pretrained {pretrained}, fold 0 (its run record: {record}): "
               f"configs/models/scgan_l2.yaml + configs/data/av2.yaml, --model.init_args.init_from {pretrained}, "
               "Adam 2e-5 / 2e-5 (betas 0.5 / 0.9), 100 generator steps, the best validation l2 min@20 at step 20",
        generator_steps=2020,
        notes=f"{what} (benchmarks/README.md, 'Pretrain on the synthetic world, fine-tune on real roads'). Seen: one "
              "real scenario of vehicles, buses and the other actors as neighbours; expects the zoo's CPU geometry, "
              "not the paper's. " + _NOT_IN_PAPER,
        **fields,
    )


register_pretrained(_av2_sample_finetuned(
    "scgan.l2_synthetic_2000steps", "benchmarks/results/transfer/runs/fold0.finetune_lr2e-05.json",
    "The zoo's Argoverse 2 checkpoint, pretrained on synthetic world version 1. On its held-out scenario it beats "
    "constant velocity on min@6 ADE / FDE and l2 min@20 at a lower ORFP; over the three folds of the sample the "
    "fine-tuned models' ORFP (5.7 %) is above constant velocity's (4.9 %), all of the excess on slow targets (< 2 m/s)",
    name="scgan.l2_av2_sample_finetuned",
    sha256="3a46f998d4187d4aaee758d48d2fa915f6b81167fb969dee17a5c9c9db4a6dec",
    metrics={
        "l2_mean3_avg": 2.094, "l2_mean3_final": 5.349, "ord_mean3_avg": 1.089, "ord_mean3_final": 2.273,
        "orfp_mean3_avg": 7.48, "orfp_mean3_final": 22.47, "l2_min3_avg": 1.779, "l2_min3_final": 4.551,
        "l2_min20_avg": 1.481, "l2_min20_final": 3.742, "spread20_final": 0.955, "min_ade_6": 1.537,
        "min_fde_6": 3.847, "miss_rate_6": 0.649, "brier_min_fde_6": 4.625,
    },
))

register_pretrained(_av2_sample_finetuned(
    "scgan.l2_synthetic_world3", "benchmarks/results/transfer_world3/runs/fold0.finetune_lr2e-05.json",
    "The zoo's Argoverse 2 checkpoint pretrained on synthetic world version 3. On its held-out scenario it beats "
    "constant velocity on min@6 ADE / FDE and l2 min@20 at a lower ORFP, and scgan.l2_av2_sample_finetuned (world 1) "
    "on min@6 ADE / FDE and l2 min@20 at about its ORFP (7.62 against 7.48 %); over the three folds of the sample the "
    "fine-tuned models' ORFP (5.62 %) is above constant velocity's (4.90 %)",
    name="scgan.l2_av2_sample_finetuned_world3",
    sha256="ebe474c89a670d6b71f697cea17dce67e9d8f84093a3b70a1d13491fd4de96c6",
    metrics={
        "l2_mean3_avg": 1.870, "l2_mean3_final": 4.640, "ord_mean3_avg": 1.015, "ord_mean3_final": 2.024,
        "orfp_mean3_avg": 7.62, "orfp_mean3_final": 21.40, "l2_min3_avg": 1.527, "l2_min3_final": 3.709,
        "l2_min20_avg": 1.206, "l2_min20_final": 2.827, "spread20_final": 1.185, "min_ade_6": 1.268,
        "min_fde_6": 2.948, "miss_rate_6": 0.484, "brier_min_fde_6": 3.699,
    },
))


@register_model(tiny=SCGAN_TINY)
def scgan_1channel(**kwargs: Any) -> SCGAN:
    """SC-GAN ablation: the T occupancy grids max-aggregated into one channel."""
    return SCGAN(**{"critic_occupancy": "max", **kwargs})


@register_model(tiny=SCGAN_TINY)
def scgan_mnet(**kwargs: Any) -> SCGAN:
    """SC-GAN ablation: the critic uses the generator's MobileNet-style timm backbone."""
    return SCGAN(**{"critic_encoder": "mobilenet", **kwargs})


@register_model(tiny=SCGAN_TINY)
def scgan_no_scene(**kwargs: Any) -> SCGAN:
    """SC-GAN ablation: the critic sees the occupancy grids and states but not the scene raster."""
    return SCGAN(**{"critic_use_scene": False, **kwargs})


@register_model(tiny=BASELINE_TINY)
def gan_no_scene(**kwargs: Any) -> BaselineGAN:
    """Baseline: MLP critic over past states + trajectory, no scene."""
    return BaselineGAN(**{"critic_type": "no_scene", **kwargs})


@register_model(tiny=BASELINE_TINY)
def gan_concat_scene(**kwargs: Any) -> BaselineGAN:
    """Baseline: MLP trajectory embedding concatenated with a scene CNN vector (Social-BiGAT style)."""
    return BaselineGAN(**{"critic_type": "concat_scene", **kwargs})


register_pretrained(_synthetic_2000steps(
    "gan_concat_scene", 1, "GAN-concat-scene, SC-GAN's baseline of Table I, at the CPU size of the 2000-step run",
    compare="; compare it with scgan.synthetic_2000steps",
    name="gan_concat_scene.synthetic_2000steps",
    sha256="1a4ed0f93366307d411704d95c152e5f1cc897b0f9e29d15d6be2d468d288fa4",
    metrics={
        "l2_mean3_avg": 2.020, "l2_mean3_final": 4.759, "ord_mean3_avg": 0.139, "ord_mean3_final": 0.495,
        "orfp_mean3_avg": 7.75, "orfp_mean3_final": 20.81, "l2_min3_avg": 1.804, "l2_min3_final": 4.193,
        "l2_min20_avg": 1.566, "l2_min20_final": 3.577, "spread20_final": 0.708, "min20_over_mean3": 0.776,
    },
))


@register_model(tiny=BASELINE_TINY)
def gan_lstm_no_scene(**kwargs: Any) -> BaselineGAN:
    """Baseline: LSTM critic over the past + future trajectory, no scene (Sophie / MATF style)."""
    return BaselineGAN(**{"critic_type": "lstm_no_scene", **kwargs})


@register_model(tiny=BASELINE_TINY)
def gan_lstm_concat_scene(**kwargs: Any) -> BaselineGAN:
    """Baseline: LSTM trajectory embedding concatenated with a scene CNN vector (Social-BiGAT style)."""
    return BaselineGAN(**{"critic_type": "lstm_concat_scene", **kwargs})
