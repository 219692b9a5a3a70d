"""Manoeuvre classes by hand, and metrics routed per class."""

from __future__ import annotations

import math

import pytest
import torch
from torchmetrics import MetricCollection

from scgan_zoo.batch import Batch
from scgan_zoo.metrics import BatchMetric, ByManoeuvre, DisplacementError
from scgan_zoo.metrics.functional.manoeuvres import MANOEUVRES, classify_manoeuvres
from tests.conftest import random_batch_dict


def _arc(radius: float, angle: float, steps: int = 8, speed: float = 10.0) -> torch.Tensor:
    """Points along a circle starting at the origin heading +x; radius > 0 turns left, < 0 right."""
    s = torch.linspace(1, steps, steps) / steps * abs(radius) * angle
    a = s / abs(radius)
    return torch.stack((abs(radius) * torch.sin(a), radius * (1 - torch.cos(a))), -1)


def _u_turn(side: float) -> torch.Tensor:
    """A 162 degree turn of radius 6 m (5 points; side 1 left, -1 right), then 3 points of 5 m straight on."""
    turn = _arc(6.0 * side, 0.9 * math.pi, steps=5)
    heading = torch.tensor([math.cos(0.9 * math.pi), side * math.sin(0.9 * math.pi)])
    return torch.cat((turn, turn[-1] + 5.0 * torch.arange(1, 4)[:, None] * heading))


CASES = {
    "stationary": torch.stack((torch.linspace(0.1, 0.8, 8), torch.zeros(8)), -1),
    "straight": torch.stack((torch.linspace(5, 40, 8), torch.zeros(8)), -1),
    "straight_left": torch.stack((torch.linspace(5, 40, 8), torch.linspace(1, 8, 8)), -1),
    "left_turn": _arc(15.0, math.pi / 2),
    "right_turn": _arc(-15.0, math.pi / 2),
    "left_u_turn": _u_turn(1.0),
    "right_u_turn": _u_turn(-1.0),
}


def test_hand_made_manoeuvres_get_their_class() -> None:
    future = torch.stack(list(CASES.values()))
    B = future.shape[0]
    history = torch.zeros(B, 5, 6)
    history[:, -1, 2] = torch.tensor([0.5, 10, 10, 8, 8, 5, 5])  # current speeds (m/s)
    valid = torch.ones(B, 8, dtype=torch.bool)
    got = [MANOEUVRES[i] for i in classify_manoeuvres(history, future, valid, 0.5)]
    assert got == list(CASES)
    valid[0, 1:] = False  # one valid point: no final heading
    assert int(classify_manoeuvres(history, future, valid, 0.5)[0]) == -1


def test_metrics_are_routed_per_class() -> None:
    d = random_batch_dict(batch_size=3)
    d["future"] = torch.stack([CASES["straight"], CASES["left_turn"], CASES["straight"]])
    d["history"][:, -1, 2] = 10.0
    batch = Batch.from_dict(d)
    preds = batch.future[:, None].repeat(1, 4, 1, 1)
    preds[1] += 1.0  # only the left turn is off, by sqrt(2) m everywhere
    by = ByManoeuvre(MetricCollection({"ade": BatchMetric(DisplacementError("avg", "min"))}))
    by.update(preds, batch)
    out = by.compute()
    assert sorted(out) == ["left_turn", "straight"]
    assert out["straight"] == {"ade": pytest.approx(0.0), "actors": 2}
    assert out["left_turn"]["ade"] == pytest.approx(math.sqrt(2)) and out["left_turn"]["actors"] == 1
