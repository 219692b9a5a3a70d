"""The Argoverse 2 submission file: the round trip, its checks (errors name the scenario), av2 reading it."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from scgan_zoo.data.av2_submission import (
    TIE_GAP,
    SubmissionError,
    check_scenarios,
    check_submission,
    read_submission,
    separate_ties,
    write_submission,
)


def _predictions(steps: int = 60) -> dict:
    g = np.random.default_rng(0)
    return {"s1": (np.array([0.5, 0.3, 0.2]), {"t1": g.normal(size=(3, steps, 2))}),
            "s2": (np.array([0.1, 0.9, 0.0]), {"t2": g.normal(size=(3, steps, 2))})}


def test_round_trip_orders_the_modes_by_probability(tmp_path) -> None:
    preds = _predictions()
    back = read_submission(write_submission(preds, tmp_path / "sub.parquet"))
    assert sorted(back) == ["s1", "s2"]
    np.testing.assert_allclose(back["s1"][0], [0.5, 0.3, 0.2])
    np.testing.assert_allclose(back["s1"][1]["t1"], preds["s1"][1]["t1"])
    np.testing.assert_allclose(back["s2"][0], [0.9, 0.1, 0.0])
    np.testing.assert_allclose(back["s2"][1]["t2"], preds["s2"][1]["t2"][[1, 0, 2]])
    table = pq.read_table(tmp_path / "sub.parquet")
    assert table.num_rows == 6 and table.column_names == [
        "scenario_id", "track_id", "probability", "predicted_trajectory_x", "predicted_trajectory_y"]


@pytest.mark.parametrize(("change", "message"), [
    (lambda p: p["s2"].__setitem__(0, np.array([0.5, 0.3, 0.3])), "scenario s2: probabilities must be non-negative and sum to 1"),
    (lambda p: p["s1"][1].__setitem__("t1", np.zeros((3, 59, 2))), r"scenario s1, track t1: trajectories must be \[K=3, 60, 2\]"),
    (lambda p: p["s1"][1]["t1"].__setitem__((0, 0, 0), np.nan), "scenario s1, track t1: non-finite"),
])
def test_malformed_submissions_name_the_scenario(tmp_path, change, message) -> None:
    preds = {k: (v[0].copy(), dict(v[1])) for k, v in _predictions().items()}
    preds = {k: list(v) for k, v in preds.items()}
    change(preds)
    with pytest.raises(SubmissionError, match=message):
        write_submission({k: tuple(v) for k, v in preds.items()}, tmp_path / "bad.parquet")
    assert not (tmp_path / "bad.parquet").exists()
    with pytest.raises(SubmissionError, match="no scenario"):
        check_submission({})


def test_reading_a_file_without_the_columns_names_it(tmp_path) -> None:
    pq.write_table(pa.table({"scenario_id": ["a"]}), tmp_path / "x.parquet")
    with pytest.raises(SubmissionError, match=r"x\.parquet: missing columns"):
        read_submission(tmp_path / "x.parquet")


def test_av2_reads_the_file_back(tmp_path) -> None:
    submission = pytest.importorskip("av2.datasets.motion_forecasting.eval.submission", exc_type=ImportError)
    write_submission(_predictions(), tmp_path / "sub.parquet")
    theirs = submission.ChallengeSubmission.from_parquet(tmp_path / "sub.parquet")
    probs, tracks = theirs.predictions["s2"]
    np.testing.assert_allclose(probs, [0.9, 0.1, 0.0])
    assert tracks["t2"].shape == (3, 60, 2)


def test_ties_are_separated_so_that_every_sort_gives_one_mode_order() -> None:
    order, p = separate_ties(np.array([0.25, 0.5, 0.25, 0.0, 0.0]))
    assert order.tolist() == [1, 0, 2, 3, 4]  # by probability, ties by index
    assert (np.diff(p) < 0).all() and np.isclose(p.sum(), 1.0)
    want = np.array([0.5, 0.25, 0.25, 0.0, 0.0]) + TIE_GAP * np.array([4, 3, 2, 1, 0])
    np.testing.assert_allclose(p, want / want.sum(), rtol=0, atol=1e-15)
    order, p = separate_ties(np.array([0.2, 0.7, 0.1]))  # no tie: only reordered
    assert order.tolist() == [1, 0, 2] and p.tolist() == [0.7, 0.2, 0.1]


def test_multi_agent_joint_modes_keep_their_order_through_the_file(tmp_path) -> None:
    """Two tracks whose mode j belongs together, with tied probabilities: every reader must pair them again."""
    probs = np.full(6, 1 / 6)
    base = np.arange(6, dtype=np.float64)[:, None, None] * np.ones((6, 60, 2))  # mode j sits at (j, j)
    sub = {"s": (probs, {"a": base, "b": base + 100.0})}
    path = write_submission(sub, tmp_path / "multi.parquet")
    p = pq.read_table(path).column("probability").to_numpy()
    assert len(set(p[:6].tolist())) == 6  # no two modes share a probability in the file
    back_probs, back = read_submission(path)["s"]
    np.testing.assert_allclose(back["b"] - back["a"], 100.0)  # mode j of a still pairs with mode j of b
    submission = pytest.importorskip("av2.datasets.motion_forecasting.eval.submission", exc_type=ImportError)
    their_probs, theirs = submission.ChallengeSubmission.from_parquet(path).predictions["s"]
    np.testing.assert_allclose(theirs["b"] - theirs["a"], 100.0)
    np.testing.assert_allclose(their_probs, back_probs)


def test_check_scenarios_names_the_missing_the_unexpected_and_wrong_tracks() -> None:
    preds = _predictions()
    check_scenarios(preds, ["s1", "s2"])
    with pytest.raises(SubmissionError, match=r"match the 3 scenarios of split 'test': 1 scenarios of split 'test' missing \(s3\)"):
        check_scenarios(preds, ["s1", "s2", "s3"], what="split 'test'")
    with pytest.raises(SubmissionError, match=r"1 scenarios not in the split \(s2\)"):
        check_scenarios(preds, ["s1"])
    with pytest.raises(SubmissionError, match=r"scenario s1: tracks \['t1'\] predicted, \['t1', 'x'\] expected"):
        check_scenarios(preds, {"s1": ["t1", "x"], "s2": None})
