"""Scoring an Argoverse 2 challenge submission file against the ground truth of the scenarios it predicts.

`score_submission(file, root)`: minADE/minFDE/miss rate/brier-minFDE at K = 1 and 6
(`scgan_zoo.metrics.leaderboard_metrics`, in the world frame) against the futures of the submission's tracks
read from the Argoverse 2 folder ``root``, and the drivable area compliance (DAC: the share of the K modes
whose points all lie in the map's drivable areas). The file format is `scgan_zoo.data.av2_submission`'s.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
import shapely
import torch

from scgan_zoo.data.av2_submission import SubmissionError, read_submission
from scgan_zoo.metrics.forecasting import leaderboard_metrics, leaderboard_names
from scgan_zoo.metrics.functional.forecasting import drivable_area_compliance
from scgan_zoo.sources.argoverse2 import find_scenarios, load_map, load_tracks


def score_submission(path: str | os.PathLike, root: str | os.PathLike, ks: tuple[int, ...] = (1, 6),
                     history_steps: int = 50, allow_missing: bool = False,
                     scenarios: Iterable[str] | None = None) -> dict[str, Any]:
    """Score a submission against its tracks' futures in the Argoverse 2 folder ``root`` (a val folder):
    leaderboard metrics (`scgan_zoo.metrics.leaderboard_metrics`) at each ``k``, in the world frame, over every
    track of the file (a multi-agent file's tracks each scored as one). Every scenario of the submission must be
    in ``root``; ground-truth points that are not observed are left out.

    The submission must predict every scenario under ``root`` (or of ``scenarios``, ids); a missing one is an
    error naming it, or with ``allow_missing`` a miss: ``miss_rate_<k>`` then
    counts each missing scenario as one missed track, the other metrics are over the scored tracks.
    ``scenarios`` / ``scenarios_expected`` / ``scenarios_missing`` / ``tracks`` say what was scored."""
    sub = read_submission(path)
    files = {p.parent.name: p for p in find_scenarios(Path(root))}
    expected = list(files) if scenarios is None else [str(s) for s in scenarios]
    unknown = [sid for sid in sorted(sub) if sid not in files]
    if unknown:
        raise SubmissionError(f"{path}: scenario {unknown[0]} is not under {root}")
    missing = [sid for sid in expected if sid not in sub]
    if missing and not allow_missing:
        raise SubmissionError(
            f"{path}: {len(missing)} of the {len(expected)} scenarios under {root} have no prediction "
            f"({', '.join(sorted(missing)[:5])}{' ...' if len(missing) > 5 else ''}); score against the folder of the "
            "submission's split, or allow_missing (--allow_missing) to count them as misses")
    board = leaderboard_metrics(ks)
    compliant = {k: [0.0, 0] for k in ks}  # (modes with every point in the drivable area, modes)
    scored_tracks = 0
    for sid, (probs, tracks) in sorted(sub.items()):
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
                raise SubmissionError(f"{path}: scenario {sid} has {future.shape[0]} future steps, the submission {steps} "
                                      "(a test-split scenario has no future to score against)")
            scored_tracks += 1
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
    values = leaderboard_names(board.compute())
    if missing:  # each missing scenario: one track missed at every k
        for name in [n for n in values if n.startswith("miss_rate_")]:
            values[name] = (values[name] * scored_tracks + len(missing)) / (scored_tracks + len(missing))
    return {"scenarios": len(sub), "scenarios_expected": len(expected), "scenarios_missing": len(missing),
            "tracks": scored_tracks, **values, **dac}


def _drivable_area(scenario: Path) -> Any:
    """The union of the scenario map's drivable areas (world frame, shapely), prepared for point tests."""
    maps = sorted(scenario.parent.glob("log_map_archive_*.json"))
    if not maps:
        raise SubmissionError(f"{scenario.parent}: no log_map_archive_*.json (the map is needed for DAC)")
    areas = [shapely.Polygon(np.asarray(a)[:, :2]) for a in load_map(maps[0]).drivable_areas]
    union = shapely.union_all([a.buffer(0) if not a.is_valid else a for a in areas])
    shapely.prepare(union)
    return union
