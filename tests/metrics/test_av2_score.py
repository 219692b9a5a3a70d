"""Scoring an Argoverse 2 submission against the shared sample's ground truth, from Python and the command."""

from __future__ import annotations

import numpy as np
import pytest

from scgan_zoo.data.av2_submission import SubmissionError, write_submission
from scgan_zoo.metrics.av2_score import score_submission


def test_score_rejects_a_scenario_not_in_the_folder(av2_sample, tmp_path) -> None:
    write_submission({"not-a-scenario": (np.ones(1), {"t": np.zeros((1, 60, 2))})}, tmp_path / "s.parquet")
    with pytest.raises(SubmissionError, match="not-a-scenario is not under"):
        score_submission(tmp_path / "s.parquet", av2_sample)


def test_the_score_command_prints_the_metrics(av2_sample, tmp_path, capsys) -> None:
    import json

    from scgan_zoo.cli import main
    from scgan_zoo.sources.argoverse2 import find_scenarios, load_tracks

    data = load_tracks(find_scenarios(av2_sample)[0])
    i = data.tracks.ids.index(data.focal_track_id)
    truth = data.tracks.states[i, 50:110, :2]
    sub = {data.scenario_id: (np.array([1.0]), {data.focal_track_id: truth[None] + np.array([0.0, 1.0])})}
    path = write_submission(sub, tmp_path / "sub.parquet")
    # the sample folder holds two more scenarios: refused, or with --allow_missing scored as two misses
    with pytest.raises(SystemExit) as refused:
        main(["score", "--predictions", str(path), "--root", str(av2_sample)])
    assert refused.value.code == 2 and "2 of the 3 scenarios" in capsys.readouterr().err
    main(["score", "--predictions", str(path), "--root", str(av2_sample), "--allow_missing"])  # in-process
    out = json.loads(capsys.readouterr().out)
    assert out["scenarios"] == 1 and out["min_fde_6"] == pytest.approx(1.0) and out["min_ade_1"] == pytest.approx(1.0)
    assert out["scenarios_expected"] == 3 and out["scenarios_missing"] == 2
    assert out["miss_rate_6"] == pytest.approx(2 / 3)  # the predicted track is no miss, the two missing ones are
    with pytest.raises(SystemExit) as bad:
        main(["score", "--predictions", str(tmp_path / "missing.parquet"), "--root", str(av2_sample)])
    assert bad.value.code == 2 and "missing.parquet" in capsys.readouterr().err
