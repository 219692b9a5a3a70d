"""Leaderboard metrics over weighted modes: hand-computed cases, the av2 convention, and av2's own code."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from scgan_zoo.metrics.forecasting import ForecastingMetrics, leaderboard_metrics, leaderboard_names
from scgan_zoo.metrics.functional.forecasting import forecasting_metrics, top_k_modes


def _case() -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Two actors, three modes over two points; truth at the origin.

    Actor 0: mode 0 ends 2.5 m off (ADE 1.25), mode 1 ends 1 m off (ADE 1.5), mode 2 ends 3 m off.
    Actor 1: mode 2 ends 0.5 m off (ADE 0.5), the others 4 m.
    """
    modes = torch.tensor([
        [[[0.0, 0.0], [2.5, 0.0]], [[2.0, 0.0], [1.0, 0.0]], [[3.0, 0.0], [3.0, 0.0]]],
        [[[4.0, 0.0], [4.0, 0.0]], [[0.0, 4.0], [0.0, 4.0]], [[0.5, 0.0], [0.0, 0.5]]],
    ])
    probs = torch.tensor([[0.5, 0.3, 0.2], [0.6, 0.3, 0.1]])
    return modes, probs, torch.zeros(2, 2, 2)


def test_hand_computed_k3_and_k1() -> None:
    modes, probs, target = _case()
    k3 = forecasting_metrics(modes, probs, target, k=3)
    # actor 0 selects mode 1 (final 1 m): ADE 1.5, p 0.3; actor 1 mode 2 (final 0.5 m): ADE 0.5, p 0.1
    assert float(k3["min_fde"]) == pytest.approx((1.0 + 0.5) / 2)
    assert float(k3["min_ade"]) == pytest.approx((1.5 + 0.5) / 2)  # not the independent minimum (1.25 + 0.5) / 2
    assert float(k3["miss_rate"]) == 0.0
    assert float(k3["brier_min_fde"]) == pytest.approx((1.0 + 0.7**2 + 0.5 + 0.9**2) / 2)
    # K = 1: the most probable mode (mode 0 of both), its probability 1 after renormalizing
    k1 = forecasting_metrics(modes, probs, target, k=1)
    assert float(k1["min_fde"]) == pytest.approx((2.5 + 4.0) / 2)
    assert float(k1["min_ade"]) == pytest.approx((1.25 + 4.0) / 2)
    assert float(k1["miss_rate"]) == 1.0  # 2.5 m and 4 m, both beyond 2 m
    assert float(k1["brier_min_fde"]) == pytest.approx(float(k1["min_fde"]))


def test_top_k_renormalizes_and_keeps_the_most_probable() -> None:
    modes, probs, _ = _case()
    chosen, p = top_k_modes(modes, probs, 2)
    assert torch.equal(chosen[1], modes[1, :2]) and torch.equal(chosen[0], modes[0, :2])
    torch.testing.assert_close(p, torch.tensor([[0.625, 0.375], [2 / 3, 1 / 3]]))
    with pytest.raises(ValueError, match="k must be in"):
        top_k_modes(modes, probs, 4)
    with pytest.raises(ValueError, match="non-negative"):
        top_k_modes(modes, -probs, 2)


def test_actors_without_a_final_point_are_left_out() -> None:
    modes, probs, target = _case()
    valid = torch.tensor([[True, True], [True, False]])
    only_first = forecasting_metrics(modes, probs, target, valid, k=3)
    assert float(only_first["min_fde"]) == pytest.approx(1.0) and float(only_first["min_ade"]) == pytest.approx(1.5)


def test_metric_accumulates_sums_over_batches() -> None:
    modes, probs, target = _case()
    split = ForecastingMetrics(k=3)
    split.update(modes[:1], probs[:1], target[:1])
    split.update(modes[1:], probs[1:], target[1:])
    whole = forecasting_metrics(modes, probs, target, k=3)
    for key, value in split.compute().items():
        assert float(value) == pytest.approx(float(whole[key])), key
    board = leaderboard_metrics(ks=(1, 3))
    board.update(modes, probs, target)
    names = leaderboard_names(board.compute())
    assert sorted(names) == sorted(f"{m}_{k}" for m in whole for k in (1, 3))
    assert names["min_fde_3"] == pytest.approx(0.75) and names["miss_rate_1"] == 1.0


def test_against_the_av2_metric_functions() -> None:
    av2 = pytest.importorskip("av2.datasets.motion_forecasting.eval.metrics")
    g = torch.Generator().manual_seed(0)
    modes = torch.randn(16, 6, 60, 2, generator=g).cumsum(2)
    target = torch.randn(16, 60, 2, generator=g).cumsum(1)
    probs = torch.rand(16, 6, generator=g)
    probs = probs / probs.sum(1, keepdim=True)
    ours = forecasting_metrics(modes, probs, target, k=6)
    ref = {"min_ade": [], "min_fde": [], "miss_rate": [], "brier_min_fde": []}
    for m, t, p in zip(modes.double().numpy(), target.double().numpy(), probs.double().numpy(), strict=True):
        fde = av2.compute_fde(m, t)
        j = int(np.argmin(fde))  # the av2 evaluation: every metric of the lowest-FDE mode
        ref["min_fde"].append(fde[j])
        ref["min_ade"].append(av2.compute_ade(m, t)[j])
        ref["miss_rate"].append(float(av2.compute_is_missed_prediction(m, t)[j]))
        ref["brier_min_fde"].append(av2.compute_brier_fde(m, t, p, normalize=True)[j])
    for key, values in ref.items():
        assert float(ours[key]) == pytest.approx(float(np.mean(values)), rel=1e-9), key


def test_top_k_modes_breaks_ties_by_the_earlier_mode() -> None:
    modes = torch.arange(4, dtype=torch.float64)[None, :, None, None].expand(1, 4, 3, 2)  # mode j everywhere at j
    chosen, p = top_k_modes(modes, torch.tensor([[0.3, 0.3, 0.3, 0.1]], dtype=torch.float64), 2)
    assert chosen[0, :, 0, 0].tolist() == [0.0, 1.0] and p[0].tolist() == [0.5, 0.5]
    chosen, _ = top_k_modes(modes, torch.tensor([[0.1, 0.3, 0.3, 0.3]], dtype=torch.float64), 1)
    assert chosen[0, :, 0, 0].tolist() == [1.0]
