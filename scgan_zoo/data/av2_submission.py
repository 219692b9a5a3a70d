"""The Argoverse 2 motion-forecasting challenge's submission file: write, read back and validate it.

The file (parquet) has one row per (scenario, track, mode): ``scenario_id`` (str), ``track_id`` (str),
``probability`` (float64; a scenario's K probabilities sum to 1), ``predicted_trajectory_x`` and
``predicted_trajectory_y`` (60 float64 each: world frame, metres, 10 Hz from 0.1 s to 6 s), the layout
of av2's ``ChallengeSubmission``. In memory a submission is ``{scenario: (probs [K], {track: traj [K, T, 2]})}``.

* `write_submission` / `read_submission`: the file <-> that mapping, both validating (`check_submission`),
  errors naming the scenario (and the file); writing is atomic.
* The single-agent challenge (one focal track per scenario) and the multi-agent one (every scored track;
  mode k of each track is the scenario's joint mode k, one probability per scenario and mode) share the
  format. av2's reader sorts all rows by probability with pandas' default (unstable) sort before grouping
  by track: tied probabilities would leave the mode order, and so the joint modes, undefined. The file's
  modes are therefore written by decreasing probability with ties separated (`separate_ties`: a 1e-9 step,
  renormalized), so that any sort puts every track's modes in the same order.
* `check_scenarios`: that a submission holds exactly the scenarios (and tracks) of a split, each missing or
  unexpected one named.

Who makes and scores one lives above: `scgan_zoo.tasks.AV2SubmissionWriter` (a predict run's samples as
weighted modes) and `scgan_zoo.metrics.av2_score.score_submission` (against the scenarios' ground truth).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from scgan_zoo.io import atomic_path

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


TIE_GAP = 1e-9
"""The step `separate_ties` puts between modes of equal probability (before renormalizing)."""


def separate_ties(probs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(order [K], probs [K])``: the modes by decreasing probability (ties: the lower index first), the
    probabilities made strictly decreasing where some are equal (mode j gets ``(K - 1 - j) * TIE_GAP`` more,
    then all are renormalized to sum to 1); without ties they are only reordered."""
    probs = np.asarray(probs, dtype=np.float64)
    order = np.argsort(-probs, kind="stable")
    p = probs[order]
    if p.size > 1 and (np.diff(p) >= 0).any():
        p = p + TIE_GAP * np.arange(p.size - 1, -1, -1)
        p = p / p.sum()
    return order, p


def check_scenarios(predictions: Mapping[str, tuple[np.ndarray, Mapping[str, np.ndarray]]],
                    expected: Mapping[str, Any] | list[str], what: str = "the split") -> None:
    """Raise `SubmissionError` unless ``predictions`` holds exactly the scenarios of ``expected`` (a list of
    scenario ids, or ``{scenario: [track ids]}`` to check the tracks too), naming the missing and unexpected
    ones (the first five of each) and how many of ``what``'s scenarios there are."""
    want = dict.fromkeys(expected) if isinstance(expected, list) else dict(expected)
    missing = [s for s in want if s not in predictions]
    extra = [s for s in predictions if s not in want]
    problems = []
    if missing:
        problems.append(f"{len(missing)} scenarios of {what} missing ({', '.join(missing[:5])}{' ...' if len(missing) > 5 else ''})")
    if extra:
        problems.append(f"{len(extra)} scenarios not in {what} ({', '.join(extra[:5])}{' ...' if len(extra) > 5 else ''})")
    for sid, tracks in want.items():
        if tracks is None or sid not in predictions:
            continue
        got = set(predictions[sid][1])
        if got != set(tracks):
            problems.append(f"scenario {sid}: tracks {sorted(got)} predicted, {sorted(tracks)} expected")
            break
    if problems:
        raise SubmissionError(f"the submission does not match the {len(want)} scenarios of {what}: " + "; ".join(problems))


def write_submission(predictions: Submission, path: str | os.PathLike, steps: int = PRED_STEPS) -> Path:
    """Validate ``predictions`` and write them to ``path`` (parquet, atomically), each scenario's modes by
    decreasing probability with ties separated (`separate_ties`)."""
    check_submission(predictions, steps)
    rows: dict[str, list[Any]] = {c: [] for c in COLUMNS}
    for sid, (probs, tracks) in predictions.items():
        order, probs = separate_ties(probs)
        for tid, traj in tracks.items():
            traj = np.asarray(traj)[order]
            for k, p in enumerate(probs):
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
