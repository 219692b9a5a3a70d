"""`PredictionWriter`: write `TrajectoryGAN.predict_step` outputs to ``.npz`` files, atomically.

Each file holds, for N actors:

==================  ===============  =======================================================
array               shape / dtype    meaning
==================  ===============  =======================================================
``samples``         [N, K, T, 2] f4  predicted future positions, metres, actor frame at t_c
``scene_id``        [N] str          ``meta["scene_id"]``
``actor_id``        [N] str          ``meta["actor_id"]``
``timestep``        [N] int64        ``meta["timestep"]`` (index t_c; -1 if absent)
``origin_world``    [N, 2] f8        actor position at t_c, world frame (only if in ``meta``)
``heading_world``   [N] f8           actor heading at t_c, world frame (only if in ``meta``)
==================  ===============  =======================================================

Files: ``predictions_rank{R}_dl{D}_batch{I:06d}.npz`` per batch (``write_interval="batch"``) or
``predictions_rank{R}.npz`` per predict run (``"epoch"``). Read one with ``np.load(path)`` (no pickle
needed: ids are unicode arrays), or a whole folder with `read_predictions`. World coordinates of actor i's
samples: ``scgan_zoo.geometry.actor_to_world(samples[i], origin_world[i], heading_world[i])``.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from lightning.pytorch import LightningModule, Trainer
from lightning.pytorch.callbacks import BasePredictionWriter

from scgan_zoo.batch import Batch
from scgan_zoo.io import atomic_path

ARRAY_KEYS = ("samples", "scene_id", "actor_id", "timestep", "origin_world", "heading_world")
_REQUIRED = ("samples", "scene_id", "actor_id", "timestep")


def prediction_output(samples: torch.Tensor, batch: Batch) -> dict[str, Any]:
    """What a task's ``predict_step`` returns for ``samples [B, K, T, 2]`` of ``batch``.

    ``samples`` float32 ``[B, K, T, 2]`` (CPU, actor frame), ``scene_id``/``actor_id`` (lists of str),
    ``timestep`` int64 ``[B]`` (-1 where ``meta`` has none), plus ``origin_world [B, 2]`` /
    ``heading_world [B]`` (float64) when every ``meta`` has them.
    """
    meta = batch.meta or [{} for _ in range(samples.shape[0])]
    out: dict[str, Any] = {
        "samples": samples.detach().float().cpu(),
        "scene_id": [str(m.get("scene_id", "")) for m in meta],
        "actor_id": [str(m.get("actor_id", "")) for m in meta],
        "timestep": torch.tensor([int(m.get("timestep", -1)) for m in meta], dtype=torch.int64),
    }
    if all("origin_world" in m for m in meta):
        out["origin_world"] = torch.tensor([list(m["origin_world"]) for m in meta], dtype=torch.float64)
    if all("heading_world" in m for m in meta):
        out["heading_world"] = torch.tensor([float(m["heading_world"]) for m in meta], dtype=torch.float64)
    return out


def _to_numpy(key: str, value: Any) -> np.ndarray:
    if isinstance(value, torch.Tensor):
        return value.detach().cpu().numpy()
    if key in ("scene_id", "actor_id"):
        return np.asarray([str(v) for v in value], dtype=np.str_)
    return np.asarray(value)


def prediction_arrays(prediction: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """The ``.npz`` arrays of one `TrajectoryGAN.predict_step` output (missing required keys are an error)."""
    missing = [k for k in _REQUIRED if k not in prediction]
    if missing:
        raise KeyError(f"PredictionWriter: prediction lacks {missing} (has {sorted(prediction)})")
    arrays = {k: _to_numpy(k, prediction[k]) for k in ARRAY_KEYS if k in prediction}
    n = arrays["samples"].shape[0]
    bad = {k: a.shape for k, a in arrays.items() if a.shape[:1] != (n,)}
    if bad:
        raise ValueError(f"PredictionWriter: arrays must share the leading size N={n}, got {bad}")
    return arrays


def concatenate_predictions(predictions: Sequence[Mapping[str, Any]]) -> dict[str, np.ndarray]:
    """Concatenate per-batch outputs along N; optional arrays are kept only if every batch has them."""
    parts = [prediction_arrays(p) for p in predictions]
    if not parts:
        raise ValueError("PredictionWriter: no predictions to concatenate")
    keys = [k for k in ARRAY_KEYS if all(k in p for p in parts)]
    return {k: np.concatenate([p[k] for p in parts], axis=0) for k in keys}


def save_npz_atomic(path: str | os.PathLike, arrays: Mapping[str, np.ndarray]) -> Path:
    """Write ``arrays`` to ``path`` atomically (`scgan_zoo.io.atomic_path`)."""
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez(f, **arrays)
    return Path(path)


def read_predictions(output_dir: str | os.PathLike) -> dict[str, np.ndarray]:
    """Load and concatenate every ``predictions_*.npz`` in ``output_dir`` (sorted by file name)."""
    files = sorted(Path(output_dir).glob("predictions_*.npz"))
    if not files:
        raise FileNotFoundError(f"no predictions_*.npz in {output_dir}")
    loaded = []
    for f in files:
        with np.load(f) as data:
            loaded.append({k: data[k] for k in data.files})
    return concatenate_predictions(loaded)


class PredictionWriter(BasePredictionWriter):
    """Write `TrajectoryGAN` predictions under ``output_dir`` (see the module docstring for the layout).

    Args:
        output_dir: folder of the ``.npz`` files (created if needed).
        write_interval: ``"batch"`` (one file per batch and rank, constant memory) or ``"epoch"`` (one file
            per rank at the end; Lightning keeps the predictions in memory until then).
        overwrite: when ``output_dir`` already holds prediction files (of an earlier run), delete them
            first (True) or refuse to start (False), so that `read_predictions` never mixes two runs.
    """

    def __init__(
        self,
        output_dir: str | os.PathLike,
        write_interval: Literal["batch", "epoch"] = "batch",
        overwrite: bool = False,
    ) -> None:
        if write_interval not in ("batch", "epoch"):
            raise ValueError(f"PredictionWriter: write_interval must be 'batch' or 'epoch', got {write_interval!r}")
        super().__init__(write_interval)
        self.output_dir = Path(output_dir)
        self.overwrite = overwrite

    def on_predict_start(self, trainer: Trainer, pl_module: LightningModule) -> None:
        old = sorted(self.output_dir.glob("predictions_*.npz"))
        if old and not self.overwrite:
            raise FileExistsError(
                f"PredictionWriter: {self.output_dir} already holds {len(old)} prediction files of an earlier run; "
                "move them, choose another output_dir, or set overwrite: true"
            )
        if old and trainer.is_global_zero:
            for p in old:
                p.unlink(missing_ok=True)
        trainer.strategy.barrier("PredictionWriter.on_predict_start")

    def on_predict_end(self, trainer: Trainer, pl_module: LightningModule) -> None:
        """Say where the predictions went (rank zero; its own count, the other ranks write beside it)."""
        if trainer.is_global_zero:
            files = len(list(self.output_dir.glob("predictions_*.npz")))
            print(f"PredictionWriter: {files} prediction files in {self.output_dir.resolve()} "
                  f"(load them with scgan_zoo.tasks.read_predictions)", flush=True)

    def write_on_batch_end(
        self,
        trainer: Trainer,
        pl_module: LightningModule,
        prediction: Any,
        batch_indices: Sequence[int] | None,
        batch: Any,
        batch_idx: int,
        dataloader_idx: int,
    ) -> None:
        name = f"predictions_rank{trainer.global_rank}_dl{dataloader_idx}_batch{batch_idx:06d}.npz"
        save_npz_atomic(self.output_dir / name, prediction_arrays(prediction))

    def write_on_epoch_end(
        self, trainer: Trainer, pl_module: LightningModule, predictions: Sequence[Any], batch_indices: Sequence[Any]
    ) -> None:
        # One dataloader: a list of batch outputs; several: a list of such lists.
        flat = [p for group in predictions for p in group] if predictions and isinstance(predictions[0], list) else predictions
        if flat:
            save_npz_atomic(self.output_dir / f"predictions_rank{trainer.global_rank}.npz", concatenate_predictions(flat))
