"""What a ground-truth future does: stationary, straight, straight-left/right, left/right turn, left/right
U-turn, the eight trajectory types of the Waymo Open Motion Dataset's classification (its thresholds).

In the actor frame at the current step (x ahead, y to the left, metres), with the start speed ``v0`` (the
current state), the final speed ``v1`` and heading ``h1`` from the last two valid future points, and
``(dx, dy)`` the final displacement:

1. ``max(v0, v1) < 2 m/s`` and ``|(dx, dy)| < 5 m``: stationary;
2. ``|h1| < pi / 6``: straight if ``|dy| < 5 m``, else straight-left (``dy > 0``) or straight-right;
3. ``h1 < -pi / 6`` and ``dy < 0``: right U-turn if ``dx < -5 m``, else right turn;
4. otherwise left U-turn if ``dx < -5 m``, else left turn.

Actors with fewer than two valid future points are ``-1`` (unclassified).

>>> future = torch.tensor([[[5.0, 0.0], [10.0, 0.0]], [[5.0, 2.0], [6.0, 8.0]]])  # 2 actors, 2 points 1 s apart
>>> history = torch.zeros(2, 1, 6); history[:, 0, 2] = 5.0  # 5 m/s now
>>> [MANOEUVRES[i] for i in classify_manoeuvres(history, future, torch.ones(2, 2, dtype=torch.bool), 1.0)]
['straight', 'left_turn']
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

MANOEUVRES = ("stationary", "straight", "straight_left", "straight_right", "left_turn", "right_turn",
              "left_u_turn", "right_u_turn")
STATIONARY_SPEED = 2.0  # m/s
STATIONARY_DISPLACEMENT = 5.0  # m
STRAIGHT_LATERAL = 5.0  # m
STRAIGHT_HEADING = math.pi / 6  # rad
U_TURN_LONGITUDINAL = -5.0  # m


def classify_manoeuvres(history: Tensor, future: Tensor, future_valid: Tensor, future_dt: float) -> Tensor:
    """Class index into `MANOEUVRES` per actor ``[B]`` (int64, -1 = unclassified); ``history [B, S, 6]`` (the
    current state last; column 2 is the speed), ``future [B, T, 2]``, ``future_valid [B, T]``, ``future_dt`` s."""
    B, T, _ = future.shape
    idx = torch.arange(T, device=future.device).expand(B, T)
    last = torch.where(future_valid, idx, -1).amax(1)  # [B]
    prev = torch.where(future_valid & (idx < last[:, None]), idx, -1).amax(1)
    ok = prev >= 0
    rows = torch.arange(B, device=future.device)
    p1 = future[rows, last.clamp_min(0)].double()
    p0 = future[rows, prev.clamp_min(0)].double()
    step = p1 - p0
    v1 = torch.linalg.vector_norm(step, dim=-1) / ((last - prev).clamp_min(1).double() * future_dt)
    h1 = torch.atan2(step[:, 1], step[:, 0])
    v0 = history[:, -1, 2].double()
    dx, dy = p1[:, 0], p1[:, 1]
    out = torch.full((B,), -1, dtype=torch.int64, device=future.device)

    def put(mask: Tensor, name: str) -> None:
        out[mask & ok & (out < 0)] = MANOEUVRES.index(name)

    put((torch.maximum(v0, v1) < STATIONARY_SPEED) & (torch.hypot(dx, dy) < STATIONARY_DISPLACEMENT), "stationary")
    straight = h1.abs() < STRAIGHT_HEADING
    put(straight & (dy.abs() < STRAIGHT_LATERAL), "straight")
    put(straight & (dy > 0), "straight_left")
    put(straight, "straight_right")
    right = (h1 < -STRAIGHT_HEADING) & (dy < 0)
    put(right & (dx < U_TURN_LONGITUDINAL), "right_u_turn")
    put(right, "right_turn")
    put(dx < U_TURN_LONGITUDINAL, "left_u_turn")
    put(torch.ones_like(ok), "left_turn")
    return out
