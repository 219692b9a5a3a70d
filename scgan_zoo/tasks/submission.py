"""Argoverse 2 motion-forecasting submissions: write, read back, validate and score the challenge's parquet.

The file has one row per (scenario, track, mode): ``scenario_id`` (str), ``track_id`` (str),
``probability`` (float64; a scenario's K probabilities sum to 1), ``predicted_trajectory_x`` and
``predicted_trajectory_y`` (60 float64 each: world frame, metres, 10 Hz from 0.1 s to 6 s), the layout
of av2's ``ChallengeSubmission``. A generative model's samples become K weighted modes with
`scgan_zoo.models.modes.samples_to_modes` (in the actor frame, then rotated into the world frame).

* `AV2SubmissionWriter`: a prediction callback (``python -m scgan_zoo predict ... --trainer.callbacks+=``)
  that writes the file at the end of the predict run, refusing an incomplete or malformed one.
* `write_submission` / `read_submission`: the file <-> ``{scenario: (probs [K], {track: traj [K, 60, 2]})}``,
  both validating (`check_submission`).
* `score_submission(file, root)`: minADE/minFDE/miss rate/brier-minFDE at K = 1 and 6 against the
  ground truth of the scenarios' focal tracks read from the Argoverse 2 folder ``root``, and the drivable
  area compliance (DAC: the share of the K modes whose 60 points all lie in the map's drivable areas).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import shapely
import torch
from lightning.pytorch import LightningModule, Trainer
from lightning.pytorch.callbacks import BasePredictionWriter

from scgan_zoo.geometry import actor_to_world
from scgan_zoo.io import atomic_path
from scgan_zoo.metrics.functional.forecasting import drivable_area_compliance
from scgan_zoo.models.modes import ModeMethod, samples_to_modes

PRED_STEPS = 60  # Argoverse 2: 6 s at 10 Hz
COLUMNS = ("scenario_id", "track_id", "probability", "predicted_trajectory_x", "predicted_trajectory_y")
Submission = dict[str, tuple[np.ndarray, dict[str, np.ndarray]]]


class SubmissionError(ValueError):
    """A submission that is incomplete or malformed (the message names the scenario or the file)."""


def check_submission(predictions: Mapping[str, tuple[np.ndarray, Mapping[str, np.ndarray]]],
                     steps: int = PRED_STEPS) -> None:
    """Raise `SubmissionError` naming the first scenario with a wrong shape, a non-finite value, or
    probabilities that are negative or do not sum to 1."""
    if not predictions:
        raise SubmissionError("the submission holds no scenario")
    for sid, (probs, tracks) in predictions.items():
        probs = np.asarray(probs, dtype=np.float64)
        if probs.ndim != 1 or probs.size < 1:
            raise SubmissionError(f"scenario {sid}: probabilities must be [K], got shape {probs.shape}")
        if not np.isfinite(probs).all() or (probs < 0).any() or not np.isclose(probs.sum(), 1.0, atol=1e-6):
            raise SubmissionError(f"scenario {sid}: probabilities must be non-negative and sum to 1, got {probs.tolist()}")
        if not tracks:
            raise SubmissionError(f"scenario {sid}: no track predicted")
        for tid, traj in tracks.items():
            traj = np.asarray(traj)
            if traj.shape != (probs.size, steps, 2):
                raise SubmissionError(
                    f"scenario {sid}, track {tid}: trajectories must be [K={probs.size}, {steps}, 2], got {traj.shape}")
            if not np.isfinite(traj).all():
                raise SubmissionError(f"scenario {sid}, track {tid}: non-finite trajectory values")


def write_submission(predictions: Submission, path: str | os.PathLike, steps: int = PRED_STEPS) -> Path:
    """Validate ``predictions`` and write them to ``path`` (parquet, atomically)."""
    check_submission(predictions, steps)
    rows: dict[str, list[Any]] = {c: [] for c in COLUMNS}
    for sid, (probs, tracks) in predictions.items():
        for tid, traj in tracks.items():
            for k, p in enumerate(np.asarray(probs, dtype=np.float64)):
                rows["scenario_id"].append(str(sid))
                rows["track_id"].append(str(tid))
                rows["probability"].append(float(p))
                rows["predicted_trajectory_x"].append(np.asarray(traj[k, :, 0], dtype=np.float64))
                rows["predicted_trajectory_y"].append(np.asarray(traj[k, :, 1], dtype=np.float64))
    table = pa.table({
        "scenario_id": pa.array(rows["scenario_id"], pa.string()), "track_id": pa.array(rows["track_id"], pa.string()),
        "probability": pa.array(rows["probability"], pa.float64()),
        "predicted_trajectory_x": pa.array(rows["predicted_trajectory_x"], pa.list_(pa.float64())),
        "predicted_trajectory_y": pa.array(rows["predicted_trajectory_y"], pa.list_(pa.float64())),
    })
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)
    return Path(path)


def read_submission(path: str | os.PathLike, steps: int = PRED_STEPS) -> Submission:
    """The submission in ``path`` as ``{scenario: (probs [K], {track: traj [K, steps, 2]})}``, modes by
    decreasing probability; validated (`check_submission`), errors name the file."""
    try:
        table = pq.read_table(path)
    except (OSError, pa.ArrowInvalid) as e:
        raise SubmissionError(f"{path}: not a readable parquet file ({e})") from e
    missing = [c for c in COLUMNS if c not in table.column_names]
    if missing:
        raise SubmissionError(f"{path}: missing columns {missing} (has {table.column_names})")
    cols = {c: table.column(c).to_pylist() for c in COLUMNS}
    grouped: dict[str, dict[str, list[tuple[float, np.ndarray]]]] = {}
    for sid, tid, p, x, y in zip(*(cols[c] for c in COLUMNS), strict=True):
        if x is None or y is None or len(x) != steps or len(y) != steps:
            raise SubmissionError(f"{path}: scenario {sid}, track {tid}: trajectories must have {steps} points")
        grouped.setdefault(str(sid), {}).setdefault(str(tid), []).append((float(p), np.stack((x, y), axis=-1)))
    out: Submission = {}
    for sid, tracks in grouped.items():
        probs = None
        trajs = {}
        for tid, modes in tracks.items():
            modes = sorted(modes, key=lambda m: -m[0])
            track_probs = np.array([m[0] for m in modes])
            if probs is not None and (track_probs.shape != probs.shape or not np.allclose(track_probs, probs)):
                raise SubmissionError(f"{path}: scenario {sid}: tracks carry different probabilities")
            probs = track_probs
            trajs[tid] = np.stack([m[1] for m in modes])
        out[sid] = (probs, trajs)
    try:
        check_submission(out, steps)
    except SubmissionError as e:
        raise SubmissionError(f"{path}: {e}") from e
    return out


def modes_in_world(samples: np.ndarray, origin_world: np.ndarray, heading_world: np.ndarray, k: int,
                   method: ModeMethod = "kmeans") -> tuple[np.ndarray, np.ndarray]:
    """``k`` weighted modes of actor-frame ``samples [N, S, T, 2]`` rotated into the world frame:
    ``(trajectories [N, k, T, 2] float64, probabilities [N, k] float64)``."""
    modes, probs = samples_to_modes(torch.as_tensor(samples), k, method=method)
    world = np.stack([actor_to_world(m.double().numpy(), o, float(h))
                      for m, o, h in zip(modes, origin_world, heading_world, strict=True)])
    return world, probs.double().numpy()


class AV2SubmissionWriter(BasePredictionWriter):
    """Write the predict run's samples as an Argoverse 2 challenge submission (module docstring).

    Args:
        output_file: the parquet file (written atomically at the end of the run).
        k: modes per track (6 on the leaderboard); the predict samples (``predict_samples``) must be >= k.
        method: how samples become modes (`scgan_zoo.models.modes.samples_to_modes`).
        require_complete: refuse to write unless every sample of the predict split was predicted (by the
            datamodule's manifest), so a run cut short by ``limit_predict_batches`` writes nothing.

    One process only (the predictions of other ranks are not gathered).
    """

    def __init__(self, output_file: str | os.PathLike, k: int = 6, method: ModeMethod = "kmeans",
                 require_complete: bool = True) -> None:
        super().__init__("batch")
        self.output_file, self.k, self.method, self.require_complete = Path(output_file), k, method, require_complete
        self._parts: list[dict[str, Any]] = []

    def on_predict_start(self, trainer: Trainer, pl_module: LightningModule) -> None:
        if trainer.world_size > 1:
            raise RuntimeError("AV2SubmissionWriter: run predict in one process (--trainer.devices 1)")
        self._parts = []

    def write_on_batch_end(self, trainer: Trainer, pl_module: LightningModule, prediction: Any,
                           batch_indices: Sequence[int] | None, batch: Any, batch_idx: int, dataloader_idx: int) -> None:
        missing = [k for k in ("origin_world", "heading_world") if k not in prediction]
        if missing:
            raise SubmissionError(f"AV2SubmissionWriter: the samples carry no {missing} (data written by `data av2`?)")
        world, probs = modes_in_world(prediction["samples"].numpy(), prediction["origin_world"].numpy(),
                                      prediction["heading_world"].numpy(), self.k, self.method)
        self._parts.append({"scene_id": list(prediction["scene_id"]), "actor_id": list(prediction["actor_id"]),
                            "modes": world, "probs": probs})

    def on_predict_end(self, trainer: Trainer, pl_module: LightningModule) -> None:
        predictions: Submission = {}
        count = 0
        for part in self._parts:
            for sid, tid, modes, probs in zip(part["scene_id"], part["actor_id"], part["modes"], part["probs"], strict=True):
                if sid in predictions and tid in predictions[sid][1]:
                    raise SubmissionError(f"AV2SubmissionWriter: scenario {sid}, track {tid} predicted twice")
                if sid in predictions:
                    raise SubmissionError(
                        f"AV2SubmissionWriter: scenario {sid} has several target tracks; the single-agent submission "
                        "takes one (convert with --targets focal)")
                predictions[sid] = (probs, {tid: modes})
                count += 1
        expected = _expected_samples(trainer)
        if self.require_complete and expected is not None and count != expected:
            raise SubmissionError(
                f"AV2SubmissionWriter: {count} of the predict split's {expected} samples were predicted; not writing "
                f"an incomplete {self.output_file} (set require_complete: false to write it anyway)")
        write_submission(predictions, self.output_file, steps=_steps(predictions))
        print(f"AV2SubmissionWriter: {len(predictions)} scenarios, k={self.k}, written to {self.output_file.resolve()}",
              flush=True)


def _steps(predictions: Submission) -> int:
    _, tracks = next(iter(predictions.values()))
    return int(next(iter(tracks.values())).shape[1])


def _expected_samples(trainer: Trainer) -> int | None:
    dm = trainer.datamodule
    manifest = getattr(dm, "manifest", None)
    split = getattr(dm, "predict_split", None)
    if not manifest or split not in manifest.get("splits", {}):
        return None
    return int(manifest["splits"][split]["samples"])


def score_submission(path: str | os.PathLike, root: str | os.PathLike, ks: tuple[int, ...] = (1, 6),
                     history_steps: int = 50) -> dict[str, Any]:
    """Score a submission against the focal tracks' futures in the Argoverse 2 folder ``root``: leaderboard
    metrics (`scgan_zoo.metrics.leaderboard_metrics`) at each ``k``, in the world frame. Every scenario of the
    submission must be in ``root``; ground-truth points that are not observed are left out."""
    from scgan_zoo.metrics.forecasting import leaderboard_metrics, leaderboard_names
    from scgan_zoo.sources.argoverse2 import find_scenarios, load_tracks

    sub = read_submission(path)
    files = {p.parent.name: p for p in find_scenarios(Path(root))}
    board = leaderboard_metrics(ks)
    compliant = {k: [0.0, 0] for k in ks}  # (modes with every point in the drivable area, modes)
    for sid, (probs, tracks) in sorted(sub.items()):
        if sid not in files:
            raise SubmissionError(f"{path}: scenario {sid} is not under {root}")
        data = load_tracks(files[sid])
        area = _drivable_area(files[sid])
        for tid, traj in tracks.items():
            if tid not in data.tracks.ids:
                raise SubmissionError(f"{path}: scenario {sid} has no track {tid}")
            i = data.tracks.ids.index(tid)
            steps = traj.shape[1]
            future = data.tracks.states[i, history_steps:history_steps + steps, :2]
            valid = data.tracks.valid[i, history_steps:history_steps + steps]
            if future.shape[0] != steps:
                raise SubmissionError(f"{path}: scenario {sid} has {future.shape[0]} future steps, the submission {steps}")
            inside = shapely.contains_xy(area, traj[..., 0], traj[..., 1])  # [K, T]; modes by probability
            for k in ks:
                modes_k = torch.as_tensor(inside[:k])
                compliant[k][0] += float(drivable_area_compliance(modes_k[None])) * modes_k.shape[0]
                compliant[k][1] += modes_k.shape[0]
            track_probs = probs
            if traj.shape[0] < max(ks):  # fewer modes than scored: copies of the last one with probability 0,
                pad = max(ks) - traj.shape[0]  # which change no metric (ties select the first mode)
                traj = np.concatenate((traj, np.repeat(traj[-1:], pad, axis=0)))
                track_probs = np.concatenate((probs, np.zeros(pad)))
            board.update(torch.as_tensor(traj)[None], torch.as_tensor(track_probs)[None],
                         torch.as_tensor(np.nan_to_num(future))[None], torch.as_tensor(valid)[None])
    dac = {f"dac_{k}": c / n for k, (c, n) in compliant.items()}
    return {"scenarios": len(sub), **leaderboard_names(board.compute()), **dac}


def _drivable_area(scenario: Path) -> Any:
    """The union of the scenario map's drivable areas (world frame, shapely), prepared for point tests."""
    from scgan_zoo.sources.argoverse2 import load_map

    maps = sorted(scenario.parent.glob("log_map_archive_*.json"))
    if not maps:
        raise SubmissionError(f"{scenario.parent}: no log_map_archive_*.json (the map is needed for DAC)")
    areas = [shapely.Polygon(np.asarray(a)[:, :2]) for a in load_map(maps[0]).drivable_areas]
    union = shapely.union_all([a.buffer(0) if not a.is_valid else a for a in areas])
    shapely.prepare(union)
    return union
