"""The Argoverse 2 challenge submission of a predict run (the Lightning part; the file is
`scgan_zoo.data.av2_submission`'s, its scoring `scgan_zoo.metrics.av2_score`'s).

`AV2SubmissionWriter`: a prediction callback (``python -m scgan_zoo predict ... --trainer.callbacks+=``) that
turns each target's samples into K weighted modes with `scgan_zoo.metrics.functional.modes.samples_to_modes`
(in the actor frame, then rotated into the world frame: `modes_in_world`), or, for the multi-agent form, the
scenario's joint modes over all its scored tracks (`joint_samples_to_modes`, in the world frame), and writes
the file at the end of the predict run after checking it against the split's scenario list (the shard
records of the dataset's manifest), refusing an incomplete, doubled or malformed one.
"""

from __future__ import annotations

import os
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from lightning.pytorch import LightningModule, Trainer
from lightning.pytorch.callbacks import BasePredictionWriter

from scgan_zoo.data.av2_submission import Submission, SubmissionError, check_scenarios, write_submission
from scgan_zoo.data.manifest import split_eligibility, split_scenes
from scgan_zoo.geometry import actor_to_world
from scgan_zoo.metrics.functional.modes import ModeMethod, joint_samples_to_modes, samples_to_modes


def modes_in_world(samples: np.ndarray, origin_world: np.ndarray, heading_world: np.ndarray, k: int,
                   method: ModeMethod = "kmeans") -> tuple[np.ndarray, np.ndarray]:
    """``k`` weighted modes of actor-frame ``samples [N, S, T, 2]`` rotated into the world frame:
    ``(trajectories [N, k, T, 2] float64, probabilities [N, k] float64)``."""
    modes, probs = samples_to_modes(torch.as_tensor(samples), k, method=method)
    return _to_world(modes.double().numpy(), origin_world, heading_world), probs.double().numpy()


def _to_world(trajectories: np.ndarray, origin_world: np.ndarray, heading_world: np.ndarray) -> np.ndarray:
    """Actor-frame ``trajectories [N, ..., T, 2]`` of N targets in the world frame (float64)."""
    return np.stack([actor_to_world(np.asarray(m, dtype=np.float64), o, float(h))
                     for m, o, h in zip(trajectories, origin_world, heading_world, strict=True)])


class AV2SubmissionWriter(BasePredictionWriter):
    """Write the predict run's samples as an Argoverse 2 challenge submission (module docstring).

    Args:
        output_file: the parquet file (written atomically at the end of the run).
        k: modes per track (6 on the leaderboard); the predict samples (``predict_samples``) must be >= k.
        method: how samples become modes (`scgan_zoo.metrics.functional.modes.samples_to_modes`).
        require_complete: refuse to write unless the file holds every scenario of the predict split, once
            (the scenario ids of its shard records; none skipped by the conversion) and every sample of it
            was predicted (by the datamodule's manifest), so a run cut short by ``limit_predict_batches``
            writes nothing. Errors name the missing, unexpected or doubled scenario.
        agents: ``"single"`` (one focal track per scenario, the single-agent challenge), ``"multi"`` (every
            target of a scenario, the scored tracks of ``--targets scored``: joint modes, the multi-agent
            challenge) or ``"auto"``: multi where the split's manifest says ``targets: scored``, else single.

    One process only (the predictions of other ranks are not gathered). The multi-agent form keeps every
    target's samples until the end of the run (``predict_samples x 60 x 2`` floats each).
    """

    def __init__(self, output_file: str | os.PathLike, k: int = 6, method: ModeMethod = "kmeans",
                 require_complete: bool = True, agents: Literal["auto", "single", "multi"] = "auto") -> None:
        super().__init__("batch")
        if agents not in ("auto", "single", "multi"):
            raise ValueError(f"AV2SubmissionWriter: agents must be 'auto', 'single' or 'multi', got {agents!r}")
        self.output_file, self.k, self.method, self.require_complete = Path(output_file), k, method, require_complete
        self.agents = agents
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
        origin, heading = prediction["origin_world"].numpy(), prediction["heading_world"].numpy()
        part: dict[str, Any] = {"scene_id": list(prediction["scene_id"]), "actor_id": list(prediction["actor_id"])}
        if self._mode(trainer) == "multi":  # joint modes need every track of the scenario: kept until the end
            # (in the actor frame, float32 as predicted; the world frame's large coordinates come in float64 later)
            part.update(samples=prediction["samples"].numpy(), origin=origin, heading=heading)
        else:
            part["modes"], part["probs"] = modes_in_world(prediction["samples"].numpy(), origin, heading, self.k,
                                                          self.method)
        self._parts.append(part)

    def _mode(self, trainer: Trainer) -> str:
        """``"single"`` or ``"multi"`` (``agents="auto"``: by the predict split's target rule)."""
        if self.agents != "auto":
            return self.agents
        manifest, split = _manifest_and_split(trainer)
        if manifest is None:
            return "single"
        return "multi" if split_eligibility(manifest, split).get("targets") == "scored" else "single"

    def on_predict_end(self, trainer: Trainer, pl_module: LightningModule) -> None:
        multi = self._mode(trainer) == "multi"
        predictions = self._joint(self._tracks()) if multi else self._single()
        count = sum(len(tracks) for _, tracks in predictions.values())
        if self.require_complete:
            self._check_complete(trainer, predictions, count)
        write_submission(predictions, self.output_file, steps=_steps(predictions))
        print(f"AV2SubmissionWriter: {len(predictions)} scenarios ({count} tracks, {'multi' if multi else 'single'}-agent), "
              f"k={self.k}, written to {self.output_file.resolve()}", flush=True)

    def _single(self) -> Submission:
        predictions: Submission = {}
        for part in self._parts:
            for sid, tid, modes, probs in zip(part["scene_id"], part["actor_id"], part["modes"], part["probs"], strict=True):
                if sid in predictions and tid in predictions[sid][1]:
                    raise SubmissionError(f"AV2SubmissionWriter: scenario {sid}, track {tid} predicted twice")
                if sid in predictions:
                    raise SubmissionError(
                        f"AV2SubmissionWriter: scenario {sid} has several target tracks; the single-agent submission "
                        "takes one (convert with --targets focal, or write the multi-agent form: agents: multi)")
                predictions[sid] = (probs, {tid: modes})
        return predictions

    def _tracks(self) -> dict[str, dict[str, np.ndarray]]:
        """``{scenario: {track: world-frame samples [S, T, 2] float64}}`` of a multi-agent run."""
        tracks: dict[str, dict[str, np.ndarray]] = {}
        for part in self._parts:
            world = _to_world(part["samples"], part["origin"], part["heading"])
            for sid, tid, samples in zip(part["scene_id"], part["actor_id"], world, strict=True):
                if tid in tracks.setdefault(sid, {}):
                    raise SubmissionError(f"AV2SubmissionWriter: scenario {sid}, track {tid} predicted twice")
                tracks[sid][tid] = samples
        return tracks

    def _joint(self, tracks: dict[str, dict[str, np.ndarray]]) -> Submission:
        """Each scenario's ``k`` joint modes over its tracks (`joint_samples_to_modes`), in the world frame."""
        predictions: Submission = {}
        for sid, by_track in tracks.items():
            ids = list(by_track)
            # centred on the scenario first: the city frame's coordinates are thousands of metres
            stacked = np.stack([by_track[t] for t in ids]).astype(np.float64)  # [A, S, T, 2]
            centre = stacked[:, :, -1].mean(axis=(0, 1))
            modes, probs = joint_samples_to_modes(torch.as_tensor(stacked - centre)[None], self.k, method=self.method)
            world = modes[0].numpy() + centre  # [k, A, T, 2]
            predictions[sid] = (probs[0].numpy(), {t: world[:, a] for a, t in enumerate(ids)})
        return predictions

    def _check_complete(self, trainer: Trainer, predictions: Submission, count: int) -> None:
        """Every scenario of the predict split once, and every sample predicted (errors name the scenario)."""
        manifest, split = _manifest_and_split(trainer)
        if manifest is None:
            return
        dm = trainer.datamodule
        ids, skipped = split_scenes(dm.root, manifest, split)
        if skipped:
            refs = ", ".join(str(s.get("ref")) for s in skipped[:5])
            raise SubmissionError(
                f"AV2SubmissionWriter: the conversion skipped {len(skipped)} scenarios of split {split!r} ({refs}); a "
                f"submission without them would be incomplete: not writing {self.output_file} (fix the files and "
                "convert again, or set require_complete: false)")
        expected = int(manifest["splits"][split]["samples"])
        if count != expected:
            raise SubmissionError(
                f"AV2SubmissionWriter: {count} of the predict split's {expected} samples were predicted; not writing "
                f"an incomplete {self.output_file} (set require_complete: false to write it anyway)")
        doubled = sorted(i for i, n in Counter(ids).items() if n > 1)
        if doubled:
            raise SubmissionError(f"AV2SubmissionWriter: split {split!r} holds scenarios {doubled[:5]} more than once")
        try:
            check_scenarios(predictions, ids, what=f"split {split!r} of {dm.root}")
        except SubmissionError as e:
            raise SubmissionError(f"AV2SubmissionWriter: {e}; not writing {self.output_file} (set require_complete: "
                                  "false to write it anyway)") from None


def _steps(predictions: Submission) -> int:
    if not predictions:
        raise SubmissionError("AV2SubmissionWriter: nothing was predicted (an empty predict split?)")
    _, tracks = next(iter(predictions.values()))
    return int(next(iter(tracks.values())).shape[1])


def _manifest_and_split(trainer: Trainer) -> tuple[dict[str, Any] | None, str | None]:
    """The datamodule's manifest and predict split, or ``(None, None)`` without them (explicit URLs)."""
    dm = trainer.datamodule
    manifest = getattr(dm, "manifest", None)
    split = getattr(dm, "predict_split", None)
    if not manifest or split not in manifest.get("splits", {}) or getattr(dm, "root", None) is None:
        return None, None
    return manifest, split
