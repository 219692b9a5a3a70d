"""DisplacementError against hand-computed ADE/FDE values."""

from __future__ import annotations

import math

import pytest
import torch

from scgan_zoo.batch import Batch
from scgan_zoo.metrics import DisplacementError, WindowMinDisplacementError
from scgan_zoo.metrics.functional import displacement_error

# One actor, ground truth at the origin, two samples, two timesteps.
# sample 0: errors (5, 1) -> ADE 3.0, FDE 1.0;  sample 1: errors (2, 3) -> ADE 2.5, FDE 3.0
PREDS = torch.tensor([[[[3.0, 4.0], [0.0, 1.0]], [[0.0, 2.0], [0.0, 3.0]]]])
TARGET = torch.zeros(1, 2, 2)


@pytest.mark.parametrize(
    ("point", "over", "expected"),
    [("avg", "mean", 2.75), ("avg", "min", 2.5), ("final", "mean", 2.0), ("final", "min", 1.0)],
)
def test_hand_computed(point, over, expected):
    m = DisplacementError(point, over)
    m.update(PREDS, TARGET)
    assert m.compute().item() == pytest.approx(expected)
    assert displacement_error(PREDS, TARGET, point=point, over_samples=over).item() == pytest.approx(expected)


def test_min_fde_is_independent_of_min_ade():
    # min-ADE comes from sample 1 (2.5) but min-FDE from sample 0 (1.0), not sample 1's 3.0.
    assert displacement_error(PREDS, TARGET, point="avg", over_samples="min").item() == pytest.approx(2.5)
    assert displacement_error(PREDS, TARGET, point="final", over_samples="min").item() == pytest.approx(1.0)


def test_mask_and_invalid_final_point():
    # Actor 0 as above but its final point is unobserved; actor 1: one sample, errors (1, 2, ...) valid.
    preds = torch.zeros(2, 2, 2, 2)
    preds[0] = PREDS[0]
    preds[1, :, 0] = torch.tensor([1.0, 0.0])
    preds[1, :, 1] = torch.tensor([0.0, 2.0])
    valid = torch.tensor([[True, False], [True, True]])
    target = torch.zeros(2, 2, 2)
    ade_mean = DisplacementError("avg", "mean")
    ade_mean.update(preds, target, valid)
    # actor 0: samples (5, 2) -> mean 3.5; actor 1: (1.5, 1.5) -> 1.5; over actors: 2.5
    assert ade_mean.compute().item() == pytest.approx(2.5)
    ade_min = DisplacementError("avg", "min")
    ade_min.update(preds, target, valid)
    assert ade_min.compute().item() == pytest.approx((2.0 + 1.5) / 2)
    fde = DisplacementError("final", "mean")
    fde.update(preds, target, valid)
    assert fde.compute().item() == pytest.approx(2.0)  # only actor 1 counts
    assert fde.count.item() == 1


def test_all_invalid_gives_nan_and_counts_nothing():
    m = DisplacementError("final", "min")
    m.update(PREDS, TARGET, torch.tensor([[True, False]]))
    assert m.count.item() == 0 and math.isnan(m.compute().item())


def test_k1_mean_equals_min():
    preds = PREDS[:, :1]
    for point in ("avg", "final"):
        a = displacement_error(preds, TARGET, point=point, over_samples="mean")
        b = displacement_error(preds, TARGET, point=point, over_samples="min")
        assert a.item() == pytest.approx(b.item()) == pytest.approx(3.0 if point == "avg" else 1.0)


def test_accumulates_over_actors_not_batches():
    g = torch.Generator().manual_seed(0)
    preds, target = torch.randn(5, 3, 4, 2, generator=g), torch.randn(5, 4, 2, generator=g)
    valid = torch.rand(5, 4, generator=g) > 0.3
    m = DisplacementError("avg", "min")
    m.update(preds[:1], target[:1], valid[:1])
    m.update(preds[1:], target[1:], valid[1:])
    # naive per-actor loop
    values = []
    for b in range(5):
        if valid[b].any():
            err = (preds[b] - target[b]).norm(dim=-1)[:, valid[b]].mean(-1)
            values.append(err.min())
    assert m.compute().item() == pytest.approx(torch.stack(values).mean().item(), rel=1e-6)


def test_batch_path_and_errors():
    m = DisplacementError()
    m.update_from_batch(PREDS, Batch(future=TARGET, future_valid=torch.ones(1, 2, dtype=torch.bool)))
    assert m.compute().item() == pytest.approx(2.75)
    with pytest.raises(ValueError, match="target must be"):
        m.update(PREDS, torch.zeros(1, 3, 2))
    with pytest.raises(ValueError, match="valid must be"):
        m.update(PREDS, TARGET, torch.ones(2, 2, dtype=torch.bool))
    with pytest.raises(ValueError, match=r"preds must be a tensor \[B, K, T, 2\]"):
        m.update(PREDS[0], TARGET)
    with pytest.raises(ValueError, match="NaN"):
        m.update(torch.full_like(PREDS, math.nan), TARGET)
    with pytest.raises(ValueError, match="reads Batch.future"):
        m.update_from_batch(PREDS, Batch(history=TARGET, history_valid=torch.ones(1, 2, dtype=torch.bool)))
    with pytest.raises(ValueError, match="over_samples"):
        DisplacementError("avg", "median")


def test_nan_at_unobserved_ground_truth_is_ignored():
    target = TARGET.clone()
    target[0, 1] = float("nan")
    valid = torch.tensor([[True, False]])
    assert displacement_error(PREDS, target, valid, "avg", "mean").item() == pytest.approx((5.0 + 2.0) / 2)


def test_sample_spread_by_hand_and_as_a_metric() -> None:
    from scgan_zoo.metrics import SampleSpread, sample_spread

    preds = torch.zeros(2, 4, 8, 2)
    preds[0, :, -1] = torch.tensor([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])  # 1 m from their mean each
    preds[1, :, 3] = 5.0  # spread before the last point does not count
    torch.testing.assert_close(sample_spread(preds), torch.tensor([1.0, 0.0]))
    metric = SampleSpread()
    metric.update(preds[:1])
    metric.update(preds[1:])
    torch.testing.assert_close(metric.compute(), torch.tensor(0.5, dtype=torch.float64))


def test_window_convention_differs_from_per_actor_best_of_k_by_hand():
    # Two pedestrians of one window, K = 2: each is best in a different sample.
    target = torch.zeros(2, 1, 2)
    preds = torch.tensor([[[[1.0, 0.0]], [[3.0, 0.0]]], [[[0.0, 3.0]], [[0.0, 1.0]]]])  # [B=2, K=2, T=1, 2]
    per_actor = DisplacementError("avg", "min")
    per_actor.update(preds, target)
    assert per_actor.compute().item() == pytest.approx(1.0)  # (1 + 1) / 2
    window = WindowMinDisplacementError("avg")
    window.update(preds, target, torch.tensor([5, 5]))
    assert window.compute().item() == pytest.approx(2.0)  # both samples sum to 4, shared: 4 / 2
    split = WindowMinDisplacementError("avg")  # the window's actors in two updates: scored as one window
    split.update(preds[:1], target[:1], torch.tensor([5]))
    split.update(preds[1:], target[1:], torch.tensor([5]))
    assert split.compute().item() == pytest.approx(2.0)
    apart = WindowMinDisplacementError("final")  # one actor per window: the per-actor minimum again
    apart.update(preds, target, torch.tensor([5, 6]))
    assert apart.compute().item() == pytest.approx(1.0)


def test_window_convention_reads_the_windows_from_the_batch():
    target = torch.zeros(2, 1, 2)
    preds = torch.tensor([[[[1.0, 0.0]], [[3.0, 0.0]]], [[[0.0, 3.0]], [[0.0, 1.0]]]])
    batch = Batch(future=target, meta=[{"window": "zara:7"}, {"window": "zara:7"}])
    m = WindowMinDisplacementError()
    args, _ = m.batch_inputs(batch)
    m.update(preds, *args)
    assert m.compute().item() == pytest.approx(2.0)
    with pytest.raises(ValueError, match=r"meta\['window'\]"):
        m.batch_inputs(Batch(future=target, meta=[{}, {}]))


def test_z_sensitivity_by_hand_and_as_a_metric() -> None:
    from scgan_zoo.metrics import ZSensitivity, pairwise_sample_distances, z_sensitivity

    # actor 0: samples 0 / (3, 0) / (0, 4) at every point (pairwise 3, 4, 5 m), noises pairwise 1, 2, sqrt 5
    preds = torch.zeros(3, 3, 8, 2)
    preds[0, 1], preds[0, 2] = torch.tensor([3.0, 0.0]), torch.tensor([0.0, 4.0])
    noise = torch.zeros(3, 3, 2)
    noise[0, 1], noise[0, 2] = torch.tensor([1.0, 0.0]), torch.tensor([0.0, 2.0])
    # actor 1: one sample 2 m off at half of the points only (mean point distance 1 m), noises 4 apart
    preds[1, 1, :4] = torch.tensor([2.0, 0.0])
    noise[1, 1] = noise[1, 2] = torch.tensor([4.0, 0.0])
    # actor 2: all noises equal -> undefined, left out of the metric
    d_x, d_z = pairwise_sample_distances(preds, noise)
    torch.testing.assert_close(d_x[0], torch.tensor([3.0, 4.0, 5.0]))
    torch.testing.assert_close(d_z[0], torch.tensor([1.0, 2.0, math.sqrt(5.0)]))
    torch.testing.assert_close(d_x[1], torch.tensor([1.0, 0.0, 1.0]))
    ratio = z_sensitivity(preds, noise)
    assert ratio[0].item() == pytest.approx(4.0 / ((3.0 + math.sqrt(5.0)) / 3))
    assert ratio[1].item() == pytest.approx((2.0 / 3) / (8.0 / 3))
    assert math.isnan(ratio[2].item())
    metric = ZSensitivity()
    metric.update(preds[:2], noise[:2])
    metric.update(preds[2:], noise[2:])
    assert metric.compute().item() == pytest.approx((ratio[0].item() + ratio[1].item()) / 2)
    with pytest.raises(ValueError, match="K >= 2"):
        z_sensitivity(preds[:, :1], noise[:, :1])
