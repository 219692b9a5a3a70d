"""Bootstrap intervals over scenes: the vectorised resampling against a naive loop, and how they scale."""

from __future__ import annotations

import statistics

import pytest
import torch

from scgan_zoo.metrics.functional.bootstrap import bootstrap_ratio, pooled_seed_mean, resample_scenes


def _naive_ratio(left: list[list[tuple[float, float]]], right: list[list[tuple[float, float]]] | None,
                 draws: list[int]) -> float:
    """The statistic on one resample (``draws``: scene indices), by loops: per seed sum the drawn scenes' sums and
    counts, divide, average over the seeds; the left side's mean over the right side's."""
    def side(seeds: list[list[tuple[float, float]]]) -> float:
        values = []
        for scenes in seeds:
            total = sum(scenes[i][0] for i in draws)
            count = sum(scenes[i][1] for i in draws)
            values.append(total / count)
        return statistics.fmean(values)

    return side(left) / side(right) if right is not None else side(left)


def _case(seed: int = 0, n: int = 7) -> tuple[torch.Tensor, ...]:
    g = torch.Generator().manual_seed(seed)
    counts_l = torch.randint(1, 50, (3, n), generator=g).double()  # 3 seeds on the left, 2 on the right
    counts_r = torch.randint(1, 50, (2, n), generator=g).double()
    sums_l = counts_l * (1 + torch.rand(3, n, generator=g))
    sums_r = counts_r * (2 + torch.rand(2, n, generator=g))
    return sums_l, counts_l, sums_r, counts_r


def test_resample_weights_are_draws_with_replacement() -> None:
    w = resample_scenes(6, 4000, seed=3)
    assert w.shape == (4000, 6) and bool((w.sum(1) == 6).all())
    assert torch.equal(w, resample_scenes(6, 4000, seed=3)) and not torch.equal(w, resample_scenes(6, 4000, seed=4))
    # each scene's draws are Binomial(6, 1/6): mean 1, variance 5/6
    assert w.double().mean().item() == pytest.approx(1.0, abs=0.02)
    assert w.double().var().item() == pytest.approx(5 / 6, abs=0.05)


def test_the_vectorised_statistic_equals_the_naive_loops() -> None:
    sums_l, counts_l, sums_r, counts_r = _case()
    n = sums_l.shape[1]
    gen = torch.Generator().manual_seed(1)
    idx = torch.randint(n, (50, n), generator=gen)
    weights = torch.zeros(50, n, dtype=torch.int64).scatter_add_(1, idx, torch.ones_like(idx))
    left = [[(float(sums_l[s, i]), float(counts_l[s, i])) for i in range(n)] for s in range(3)]
    right = [[(float(sums_r[s, i]), float(counts_r[s, i])) for i in range(n)] for s in range(2)]
    fast = pooled_seed_mean(sums_l, counts_l, weights) / pooled_seed_mean(sums_r, counts_r, weights)
    naive = [_naive_ratio(left, right, row.tolist()) for row in idx]
    assert fast.tolist() == pytest.approx(naive, rel=1e-12)
    alone = pooled_seed_mean(sums_l, counts_l, weights)
    assert alone.tolist() == pytest.approx([_naive_ratio(left, None, row.tolist()) for row in idx], rel=1e-12)


def test_interval_is_the_percentiles_of_the_naive_resamples() -> None:
    sums_l, counts_l, sums_r, counts_r = _case(seed=2)
    n, resamples = sums_l.shape[1], 400
    value, low, high = bootstrap_ratio(sums_l, counts_l, sums_r, counts_r, resamples=resamples, seed=5)
    left = [[(float(sums_l[s, i]), float(counts_l[s, i])) for i in range(n)] for s in range(3)]
    right = [[(float(sums_r[s, i]), float(counts_r[s, i])) for i in range(n)] for s in range(2)]
    assert value == pytest.approx(_naive_ratio(left, right, list(range(n))), rel=1e-12)  # all scenes once
    # the same resamples, drawn again, and their 2.5 / 97.5 % points by sorting (linear interpolation)
    w = resample_scenes(n, resamples, seed=5)
    stats = sorted(_naive_ratio(left, right, [i for i in range(n) for _ in range(int(row[i]))]) for row in w)

    def percentile(q: float) -> float:
        pos = q * (len(stats) - 1)
        lo = int(pos)
        return stats[lo] + (pos - lo) * (stats[min(lo + 1, len(stats) - 1)] - stats[lo])

    assert (low, high) == pytest.approx((percentile(0.025), percentile(0.975)), rel=1e-12)
    assert low < value < high


def test_width_shrinks_as_one_over_the_root_of_the_scenes() -> None:
    sums_l, counts_l, sums_r, counts_r = _case(seed=4, n=30)
    _, lo1, hi1 = bootstrap_ratio(sums_l, counts_l, sums_r, counts_r, resamples=4000)
    four = [t.repeat(1, 4) for t in (sums_l, counts_l, sums_r, counts_r)]  # the same scenes, each 4 times
    _, lo4, hi4 = bootstrap_ratio(*four, resamples=4000)
    assert (hi4 - lo4) / (hi1 - lo1) == pytest.approx(0.5, abs=0.06)


def test_identical_scenes_give_a_point_and_bad_input_is_refused() -> None:
    sums, counts = torch.full((2, 5), 3.0), torch.full((2, 5), 2.0)
    assert bootstrap_ratio(sums, counts, sums * 2, counts, resamples=100) == pytest.approx((0.5, 0.5, 0.5))
    with pytest.raises(ValueError, match="same scenes"):
        bootstrap_ratio(sums, counts, sums[:, :4], counts[:, :4])
    with pytest.raises(ValueError, match="both"):
        bootstrap_ratio(sums, counts, sums)
    with pytest.raises(ValueError, match="level"):
        bootstrap_ratio(sums, counts, level=95)
