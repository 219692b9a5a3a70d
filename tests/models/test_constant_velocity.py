"""Constant velocity: hand-computed extrapolations, gaps, the generator API and the registry entry."""

from __future__ import annotations

import math

import torch

from scgan_zoo.models import create_model
from scgan_zoo.models.constant_velocity import FUTURE_DT, extrapolate, future_times


def test_future_times_are_the_papers() -> None:
    torch.testing.assert_close(future_times(), torch.tensor([0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0]))
    assert FUTURE_DT == 0.5


def test_extrapolation_by_hand() -> None:
    h = torch.zeros(2, 5, 6)
    h[0, -1] = torch.tensor([1.0, 2.0, 4.0, 9.9, math.pi / 2, 0.3])  # 4 m/s heading +y from (1, 2)
    h[1, 2] = torch.tensor([0.0, 0.0, 2.0, 0.0, 0.0, 0.0])  # last observed 0.2 s before now, 2 m/s along +x
    valid = torch.tensor([[True] * 5, [True, True, True, False, False]])
    out = extrapolate(h, valid, torch.tensor([0.5, 1.0]))
    torch.testing.assert_close(out[0], torch.tensor([[1.0, 4.0], [1.0, 6.0]]), atol=1e-6, rtol=0)
    torch.testing.assert_close(out[1], torch.tensor([[1.4, 0.0], [2.4, 0.0]]), atol=1e-6, rtol=0)


def test_nothing_observed_stays_at_the_origin() -> None:
    h = torch.randn(1, 5, 6)
    out = extrapolate(h, torch.zeros(1, 5, dtype=torch.bool), future_times())
    assert torch.equal(out, torch.zeros(1, 8, 2))


def test_registry_entry_has_the_generator_api(make_batch) -> None:
    model = create_model("constant_velocity")
    assert sum(p.numel() for p in model.parameters()) == 0 and model.future_steps == 8
    batch = make_batch(batch_size=3)
    samples = model.generator(batch, num_samples=20)
    assert samples.shape == (3, 20, 8, 2)
    assert torch.equal(samples[:, 0], samples[:, 19])
    assert model.generator(batch, noise=torch.zeros(3, 4, 0)).shape == (3, 4, 8, 2)


def test_linear_fit_is_the_least_squares_line_by_hand() -> None:
    from scgan_zoo.models.constant_velocity import line_fit

    # x at t = -0.2, -0.1, 0: (-2.0, -1.2, 0.2); the fit: slope 11 m/s, mean x -1.0 at mean t -0.1 s
    h = torch.zeros(2, 3, 6)
    h[:, :, 0] = torch.tensor([-2.0, -1.2, 0.2])
    h[:, :, 1] = torch.tensor([1.0, 1.0, 1.0])
    valid = torch.ones(2, 3, dtype=torch.bool)
    valid[1, :2] = False  # one observed row: no slope, the point itself
    out = line_fit(h, valid, torch.tensor([0.5, 1.0]), history_dt=0.1)
    torch.testing.assert_close(out[0], torch.tensor([[-1.0 + 11 * 0.6, 1.0], [-1.0 + 11 * 1.1, 1.0]]))
    torch.testing.assert_close(out[1], torch.tensor([[0.2, 1.0], [0.2, 1.0]]))
    none = line_fit(h, torch.zeros(2, 3, dtype=torch.bool), torch.tensor([0.5]), history_dt=0.1)
    assert torch.equal(none, torch.zeros(2, 1, 2))


def test_linear_fit_zoo_model_follows_the_time_layout(make_batch) -> None:
    from scgan_zoo.models import create_model
    from scgan_zoo.schema import PAPER_LAYOUT

    model = create_model("linear_fit")
    assert model.generator.fit == "linear" and model.time_layout == PAPER_LAYOUT
    batch = make_batch(batch_size=3)
    out = model(batch, num_samples=4)
    assert out.shape == (3, 4, 8, 2) and torch.equal(out[:, 0], out[:, 3])
