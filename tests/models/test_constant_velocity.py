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
