"""Constant-velocity extrapolation (the generators' output prior and the zoo's ``constant_velocity`` row) and
the least-squares line through the observed positions (the ``linear_fit`` row of the ETH/UCY tables).

The first thing a reader of a forecasting table checks a model against: keep the speed and heading
of the last observed state. In the actor frame the current state is at the origin heading along +x,
so its extrapolation is ``(v t, 0)``; the general formula is used so histories whose last step is
unobserved extrapolate from their last observed one.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor, nn

from scgan_zoo.batch import Batch
from scgan_zoo.models.registry import register_model
from scgan_zoo.schema import FUTURE_STEPS, FUTURE_STRIDE, PAPER_LAYOUT, TimeLayout

TRACK_DT = 0.1  # s between 10 Hz track steps (history)
FUTURE_DT = FUTURE_STRIDE * TRACK_DT  # s between future points (2 Hz)


def future_times(future_steps: int = FUTURE_STEPS, future_dt: float = FUTURE_DT) -> Tensor:
    """Times of the future points after the current one: ``[future_dt, 2 future_dt, ...]`` (s), ``[T]``."""
    return torch.arange(1, future_steps + 1, dtype=torch.float32) * future_dt


def extrapolate(history: Tensor, history_valid: Tensor, times: Tensor, history_dt: float = TRACK_DT) -> Tensor:
    """Extrapolate the last observed state at constant speed and heading.

    Args:
        history: states ``[B, S, 6]`` ``[x, y, v, a, heading, heading_rate]`` (m, m/s, rad; oldest first).
        history_valid: observed flags ``[B, S]``; actors with no observed step stay at the origin.
        times: ``[T]`` seconds after the *current* step (the last row of the history).
        history_dt: seconds between history steps.

    Returns ``[B, T, 2]`` positions: ``p + v (t + lag) (cos h, sin h)`` of the last observed state
    ``(p, v, h)``, ``lag`` the time since it was observed.
    """
    B, S, _ = history.shape
    steps = torch.arange(S, device=history.device)
    last = torch.where(history_valid.bool(), steps, -1).amax(dim=1)  # [B], -1 when nothing was observed
    state = history[torch.arange(B, device=history.device), last.clamp_min(0)]  # [B, 6]
    observed = (last >= 0).to(history.dtype)
    lag = (S - 1 - last.clamp_min(0)).to(history.dtype) * history_dt
    t = times.to(history)[None] + lag[:, None]  # [B, T]
    heading = state[:, 4:5]
    step = state[:, 2:3] * t
    xy = state[:, None, 0:2] + torch.stack((step * torch.cos(heading), step * torch.sin(heading)), dim=-1)
    return xy * observed[:, None, None]


def line_fit(history: Tensor, history_valid: Tensor, times: Tensor, history_dt: float = TRACK_DT) -> Tensor:
    """Extrapolate the least-squares line through the observed positions (Social-GAN's "Linear" baseline).

    Per actor and coordinate, ``p(t) = a + b t`` minimises the squared error over the observed history
    rows (times ``-(S - 1) dt .. 0``); one observed row gives ``b = 0``, none the origin. ``times [T]``
    are seconds after the current step; returns ``[B, T, 2]``.

    >>> h = torch.zeros(1, 3, 6); h[0, :, 0] = torch.tensor([-2.0, -1.2, 0.2])  # x at t = -0.2, -0.1, 0 s
    >>> round(line_fit(h, torch.ones(1, 3), torch.tensor([0.1]), history_dt=0.1)[0, 0, 0].item(), 4)  # slope 11 m/s
    1.2
    """
    S = history.shape[1]
    t = (torch.arange(S, device=history.device, dtype=history.dtype) - (S - 1)) * history_dt  # [S]
    w = history_valid.to(history.dtype)  # [B, S]
    n = w.sum(1, keepdim=True).clamp_min(1.0)
    t_mean = (w * t).sum(1, keepdim=True) / n  # [B, 1]
    p = history[..., 0:2]
    p_mean = (w[..., None] * p).sum(1) / n  # [B, 2]
    dt_ = (t - t_mean) * w  # [B, S]
    var = (dt_ * (t - t_mean)).sum(1, keepdim=True)  # [B, 1]
    slope = torch.where(var > 1e-12, (dt_[..., None] * (p - p_mean[:, None])).sum(1) / var.clamp_min(1e-12), 0.0)
    future = p_mean[:, None] + slope[:, None] * (times.to(history)[None, :, None] - t_mean[..., None])
    return torch.where(w.sum(1)[:, None, None] > 0, future, torch.zeros_like(future))


class ConstantVelocityGenerator(nn.Module):
    """``batch -> [B, K, T, 2]``: K copies of the constant-velocity extrapolation (no parameters).

    Has the generator API of the zoo (``noise_dim`` 0, ``num_samples``, ``noise`` accepted and ignored
    but for its sample count), so every evaluation path treats it like a trained generator.
    """

    noise_dim = 0

    def __init__(
        self, future_steps: int = FUTURE_STEPS, future_dt: float = FUTURE_DT, history_dt: float = TRACK_DT,
        fit: str = "constant_velocity",
    ) -> None:
        super().__init__()
        if fit not in ("constant_velocity", "linear"):
            raise ValueError(f"ConstantVelocityGenerator: fit must be 'constant_velocity' or 'linear', got {fit!r}")
        self.fit = fit
        self.future_steps = future_steps
        self.history_dt = float(history_dt)
        self.register_buffer("times", future_times(future_steps, future_dt), persistent=False)

    def forward(self, batch: Batch, num_samples: int = 1, noise: Tensor | None = None) -> Tensor:
        if noise is not None:
            num_samples = noise.shape[1]
        if num_samples < 1:
            raise ValueError(f"ConstantVelocityGenerator: num_samples must be >= 1, got {num_samples}")
        extend = extrapolate if self.fit == "constant_velocity" else line_fit
        traj = extend(*batch.require("history", "history_valid", by=type(self).__name__), self.times, self.history_dt)
        return traj[:, None].expand(-1, num_samples, -1, -1)

    def sample(self, batch: Batch, num_samples: int = 1) -> Tensor:
        return self(batch, num_samples=num_samples)


class ConstantVelocity(nn.Module):
    """The constant-velocity model: a parameter-free ``.generator`` (no critic, nothing to train).

    Evaluate it with ``python -m scgan_zoo test --config configs/models/constant_velocity.yaml``
    (`scgan_zoo.tasks.ForecastEvaluation`).
    """

    def __init__(self, time_layout: TimeLayout | None = None, fit: str = "constant_velocity") -> None:
        """``time_layout``: the data's `TimeLayout` (None: the paper's); ``fit``: ``"constant_velocity"`` (the
        last observed state held) or ``"linear"`` (the least-squares line through the observed positions)."""
        super().__init__()
        self.time_layout = time_layout or PAPER_LAYOUT
        lay = self.time_layout
        self.generator = ConstantVelocityGenerator(lay.future_steps, lay.future_dt, lay.history_dt, fit)

    @property
    def future_steps(self) -> int:
        return self.generator.future_steps

    def forward(self, batch: Batch, num_samples: int = 1, noise: Tensor | None = None) -> Tensor:
        return self.generator(batch, num_samples=num_samples, noise=noise)


@register_model
def constant_velocity(**kwargs: Any) -> ConstantVelocity:
    """Constant velocity: the last observed speed and heading, held for the whole horizon."""
    return ConstantVelocity(**kwargs)


@register_model
def linear_fit(**kwargs: Any) -> ConstantVelocity:
    """Linear: the least-squares line through the observed positions (Social-GAN's "Linear" row)."""
    return ConstantVelocity(**{"fit": "linear", **kwargs})
