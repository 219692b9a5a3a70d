"""`ForecastTask`: what every zoo task shares (metrics, seeded evaluation, prediction, the geometry check),
and `ForecastEvaluation`, the task of models that are not trained (``constant_velocity``).

A subclass provides ``self.model`` and ``hparams.eval_samples`` / ``hparams.predict_samples``, and adds
training; `sample` (``self.model.generator(batch, num_samples=K) -> [B, K, T, 2]`` by default) and
`log_evaluation_extras` are its hooks.
"""

from __future__ import annotations

from typing import Any

import torch
from lightning.pytorch import LightningModule
from lightning.pytorch.utilities import rank_zero_warn
from torch import Tensor, nn
from torchmetrics import MetricCollection

from scgan_zoo.batch import Batch
from scgan_zoo.checks import check_counts
from scgan_zoo.metrics import paper_metrics
from scgan_zoo.metrics.forecasting import LeaderboardFromSamples
from scgan_zoo.models import create_model
from scgan_zoo.tasks.lightning_compat import instantiated_by_cli
from scgan_zoo.tasks.predict_writer import prediction_output
from scgan_zoo.tasks.randomness import seeded_rng, step_seed

LEADERBOARD_MODES = 6  # the modes made from the samples for the leaderboards' metrics (K = 1 and 6)


class ForecastTask(LightningModule):
    """Base of the trajectory-forecasting tasks: validation/test metrics and prediction from ``model.generator``."""

    def configure_metrics(self) -> None:
        """``val/`` and ``test/`` clones of the paper's metric collection; with ``hparams.leaderboard`` also
        the leaderboards' metrics (`LeaderboardFromSamples`: K = 1 and 6 of 6 modes made from the evaluation
        samples by `samples_to_modes`), logged as ``{val,test}/min_ade_6``, ``.../brier_min_fde_6``, ..."""
        metrics: MetricCollection = paper_metrics()
        self.val_metrics = metrics.clone(prefix="val/")
        self.test_metrics = metrics.clone(prefix="test/")
        self.leaderboard_modes = LEADERBOARD_MODES if self.hparams.get("leaderboard", False) else None
        if self.leaderboard_modes is not None:
            if self.hparams.eval_samples < self.leaderboard_modes:
                raise ValueError(f"{type(self).__name__}: leaderboard needs eval_samples >= {self.leaderboard_modes}")
            self.val_leaderboard = LeaderboardFromSamples(self.leaderboard_modes)
            self.test_leaderboard = LeaderboardFromSamples(self.leaderboard_modes)

    def forward(self, batch: Batch, num_samples: int = 1, noise: Tensor | None = None) -> Tensor:
        """Sample ``[B, K, T, 2]`` trajectories (actor frame, metres); refuses rasters of another geometry."""
        self._check_geometry(batch)
        return self.model.generator(batch, num_samples=num_samples, noise=noise)

    def sample(self, batch: Batch, num_samples: int) -> Tensor:
        """``num_samples`` trajectories per actor ``[B, K, T, 2]`` for evaluation and prediction (hook)."""
        return self.model.generator(batch, num_samples=num_samples)

    def log_evaluation_extras(self, batch: Batch, stage: str) -> None:
        """Log what a model adds to the metrics in validation/test (hook; e.g. a likelihood)."""

    def validation_step(self, batch: Batch, batch_idx: int, dataloader_idx: int = 0) -> None:
        self._evaluate(batch, batch_idx, self.val_metrics, "val")

    def test_step(self, batch: Batch, batch_idx: int, dataloader_idx: int = 0) -> None:
        self._evaluate(batch, batch_idx, self.test_metrics, "test")

    def on_validation_epoch_end(self) -> None:
        self._log_diversity_ratio("val/")
        self._note_missing_regions("val/")
        self._log_leaderboard("val/")

    def on_test_epoch_end(self) -> None:
        self._log_diversity_ratio("test/")
        self._note_missing_regions("test/")
        self._log_leaderboard("test/")

    def _log_leaderboard(self, prefix: str) -> None:
        if self.leaderboard_modes is None:
            return
        board = self.val_leaderboard if prefix == "val/" else self.test_leaderboard
        if not board.update_called:
            return
        values = board.compute()  # global already (the metrics synchronize in compute)
        self.log_dict({prefix + k: v for k, v in values.items()}, on_step=False, on_epoch=True, sync_dist=True)
        board.reset()

    def _note_missing_regions(self, prefix: str) -> None:
        """Say (once per split) that the off-road columns are NaN because no evaluated actor had a drivable
        region (data without a map, e.g. ETH/UCY), rather than leave a reader to guess."""
        metrics = self.val_metrics if prefix == "val/" else self.test_metrics
        ord_avg = metrics[f"{prefix}ord_mean3_avg"]
        noted = self.__dict__.setdefault("_noted_missing_regions", set())
        if prefix in noted or not ord_avg.update_called or not torch.isnan(ord_avg.compute()).item():
            return
        noted.add(prefix)
        rank_zero_warn(
            f"{prefix}ord_* and {prefix}orfp_* are NaN: no evaluated actor has a drivable region (data without a "
            "map, such as ETH/UCY); the off-road metrics skip such actors instead of counting them as on-road"
        )

    def _log_diversity_ratio(self, prefix: str) -> None:
        """``<prefix>min20_over_mean3``: l2 min@20 avg / l2 mean@3 avg (1 = collapsed samples; lower = more
        useful diversity)."""
        metrics = self.val_metrics if prefix == "val/" else self.test_metrics
        mean3, min20 = metrics[f"{prefix}l2_mean3_avg"], metrics[f"{prefix}l2_min20_avg"]
        if not (mean3.update_called and min20.update_called):
            return
        ratio = min20.compute() / mean3.compute().clamp_min(1e-9)
        # Already global (the metrics synchronize in compute); the sync keeps Lightning's DDP check quiet.
        self.log(f"{prefix}min20_over_mean3", ratio, on_step=False, on_epoch=True, sync_dist=True)

    def _check_geometry(self, batch: Batch) -> None:
        """Fail clearly if the data's time layout or raster (its size, and its geometry when the batch carries
        one) is not the model's."""
        model_layout = getattr(self.model, "time_layout", None)
        if model_layout is not None and batch.time_layout is not None and batch.time_layout != model_layout:
            raise ValueError(
                f"{type(self).__name__}: the data's time layout ({batch.time_layout}) differs from the model's "
                f"({model_layout}); set the model's time_layout to the dataset's (see its manifest.json) or leave "
                "it null in the config to take the data's"
            )
        model_geometry = getattr(self.model, "geometry", None)
        if model_geometry is None:
            return
        if batch.raster is not None and tuple(batch.raster.shape[-2:]) != (model_geometry.height, model_geometry.width):
            raise ValueError(
                f"{type(self).__name__}: the batch's raster is {tuple(batch.raster.shape[-2:])} pixels but the model's "
                f"geometry is {model_geometry}; use data written with that geometry"
            )
        if batch.raster_geometry is not None and batch.raster_geometry != model_geometry:
            raise ValueError(
                f"{type(self).__name__}: the data's raster geometry {batch.raster_geometry} differs from the model's "
                f"{model_geometry}; set the model's height/width/resolution/origin to the dataset's "
                "(see its manifest.json) or rewrite the dataset"
            )

    def _eval_seed(self, batch_idx: int) -> int:
        """Fixed evaluation seed per (rank, batch): the same weights give the same samples and metrics."""
        return step_seed(0, self.global_rank, batch_idx)

    def _evaluate(self, batch: Batch, batch_idx: int, metrics: MetricCollection, stage: str) -> None:
        self._check_geometry(batch)
        self.log_evaluation_extras(batch, stage)
        with seeded_rng(self.device, self._eval_seed(batch_idx)):
            samples = self.sample(batch, self.hparams.eval_samples)
        metrics.update(samples, batch)
        self.log_dict(metrics, on_step=False, on_epoch=True, batch_size=samples.shape[0])
        if self.leaderboard_modes is not None:
            (self.val_leaderboard if stage == "val" else self.test_leaderboard).update(samples, batch)

    def on_fit_end(self) -> None:
        """Print the last validation metrics as a table (rank zero)."""
        rows = {k: v for k, v in self.trainer.callback_metrics.items() if k.startswith("val/")}
        if rows and self.trainer.is_global_zero:
            width = max(len(k) for k in rows)
            lines = [f"{'metric':<{width}}  value", f"{'-' * width}  ----------"]
            lines += [f"{k:<{width}}  {float(v):.4f}" for k, v in sorted(rows.items())]
            steps = getattr(self, "generator_steps", self.global_step)
            print(f"Validation metrics after {steps} generator steps:\n" + "\n".join(lines))

    def predict_step(self, batch: Batch, batch_idx: int, dataloader_idx: int = 0) -> dict[str, Any]:
        """``predict_samples`` trajectories per actor with their ids (see `PredictionWriter`).

        Returns a dict: ``samples`` float32 ``[B, K, T, 2]`` (CPU, actor frame), ``scene_id`` and
        ``actor_id`` (lists of str), ``timestep`` int64 ``[B]`` (-1 where ``meta`` has none), and
        ``origin_world [B, 2]`` / ``heading_world [B]`` (float64) when every ``meta`` has them.
        """
        self._check_geometry(batch)
        with seeded_rng(self.device, self._eval_seed(batch_idx)):
            samples = self.sample(batch, self.hparams.predict_samples)
        return prediction_output(samples, batch)


class ForecastEvaluation(ForecastTask):
    """Validation, test and prediction of a model that is not trained (e.g. ``constant_velocity``).

    Args:
        model: an ``nn.Module`` with ``.generator`` or a zoo name for `create_model`.
        model_kwargs: keyword arguments for `create_model` when ``model`` is a name.
        eval_samples: samples per actor in validation/test (the metrics need >= 20).
        predict_samples: samples per actor returned by `predict_step`.
        leaderboard: also score the leaderboards' metrics in validation/test (`ForecastTask.configure_metrics`).

    ``fit`` is refused: there is nothing to train.
    """

    def __init__(
        self,
        model: nn.Module | str = "constant_velocity",
        model_kwargs: dict[str, Any] | None = None,
        eval_samples: int = 20,
        predict_samples: int = 20,
        leaderboard: bool = False,
    ) -> None:
        super().__init__()
        check_counts("ForecastEvaluation", eval_samples=eval_samples, predict_samples=predict_samples)
        if model_kwargs and not isinstance(model, str):
            raise ValueError("ForecastEvaluation: model_kwargs only applies when `model` is a zoo name")
        self.save_hyperparameters(ignore=[] if instantiated_by_cli() or isinstance(model, str) else ["model"])
        if isinstance(model, str):
            model = create_model(model, **(model_kwargs or {}))
        if not isinstance(getattr(model, "generator", None), nn.Module):
            raise TypeError(f"ForecastEvaluation: model {type(model).__name__} has no nn.Module `.generator`")
        self.model = model
        self.configure_metrics()

    def on_fit_start(self) -> None:
        raise RuntimeError(
            f"ForecastEvaluation: {type(self.model).__name__} is not trained; run `validate`, `test` or `predict`"
        )

    def training_step(self, batch: Batch, batch_idx: int) -> None:
        self.on_fit_start()

    def configure_optimizers(self) -> list[torch.optim.Optimizer]:
        return []
