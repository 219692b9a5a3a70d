"""The context pedestrians (never prediction targets): crossing on crosswalks, waiting at the kerb before and
after, or walking/standing on the sidewalks, valid the whole scene."""

from __future__ import annotations

import math

import numpy as np

from scgan_zoo.geometry import HEADING, V
from scgan_zoo.scene import DT
from scgan_zoo.sources.synthetic.config import SyntheticWorldConfig
from scgan_zoo.sources.synthetic.layout import Layout


def spawn_pedestrians(
    rng: np.random.Generator, cfg: SyntheticWorldConfig, layout: Layout
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pedestrians (local frame): ``[P, T, 6]`` true states, ``[P, T]`` valid, ``[P, 2]`` sizes."""
    T = cfg.num_steps
    n = int(rng.integers(cfg.num_pedestrians[0], cfg.num_pedestrians[1] + 1))
    t = np.arange(T) * DT
    states = np.zeros((n, T, 6))
    arms = list(layout.arms.values())
    with_cw = [a for a in arms if a.crosswalk is not None]
    w = layout.width
    for p in range(n):
        speed = float(rng.uniform(1.0, 1.6))
        if with_cw and rng.random() < 0.6:
            arm = with_cw[int(rng.integers(len(with_cw)))]
            s_c = arm.start + float(rng.uniform(arm.crosswalk[0] + 0.5, arm.crosswalk[1] - 0.5))
            lat = np.array([-arm.n_out * w - 2.0, arm.n_in * w + 2.0])
            if rng.random() < 0.5:
                lat = lat[::-1]
            a, b = arm.point(s_c, lat[0]), arm.point(s_c, lat[1])
            t_start = float(rng.uniform(-6.0, 10.0))
        else:
            arm = arms[int(rng.integers(len(arms)))]
            side = arm.n_in * w + float(rng.uniform(1.5, 3.0))
            if rng.random() < 0.5:
                side = -arm.n_out * w - float(rng.uniform(1.5, 3.0))
            s0, s1 = arm.start + 1.0, arm.end
            s_a = float(rng.uniform(s0, s1))
            s_b = s1 if rng.random() < 0.5 else s0
            if rng.random() < 0.2:
                speed = 0.0
            t_start = float(rng.uniform(-2.0, 2.0))
            if arm.kappa != 0.0 and abs(s_b - s_a) > 1e-6:  # along a bent sidewalk: follow it
                states[p] = _walk(arm.line(s_a, s_b, side), t - t_start, speed)
                continue
            a, b = arm.point(s_a, side), arm.point(s_b, side)
            if np.linalg.norm(b - a) < 1e-6:
                b = a + arm.u * 1e-3
        d = b - a
        length = float(np.linalg.norm(d))
        along = np.clip((t - t_start) * speed, 0.0, length)
        moving = (t >= t_start) & (along < length) & (speed > 0)
        states[p, :, :2] = a + along[:, None] * (d / length)
        states[p, :, V] = np.where(moving, speed, 0.0)
        states[p, :, HEADING] = math.atan2(d[1], d[0])
        if T > 1:
            states[p, :, 3] = np.gradient(states[p, :, V], DT)
    return states, np.ones((n, T), dtype=bool), np.full((n, 2), 0.6)


def _walk(path: np.ndarray, elapsed: np.ndarray, speed: float) -> np.ndarray:
    """``[T, 6]`` states walking polyline ``path`` [K, 2] at ``speed`` from ``elapsed`` = 0 s on (at its start
    before, at its end after), heading along the path's segment underfoot."""
    step = np.diff(path, axis=0)
    cum = np.concatenate([[0.0], np.cumsum(np.hypot(step[:, 0], step[:, 1]))])
    along = np.clip(elapsed * speed, 0.0, cum[-1])
    states = np.zeros((elapsed.shape[0], 6))
    states[:, 0], states[:, 1] = np.interp(along, cum, path[:, 0]), np.interp(along, cum, path[:, 1])
    seg = np.minimum(np.searchsorted(cum, along, side="right") - 1, len(step) - 1)
    states[:, HEADING] = np.arctan2(step[seg, 1], step[seg, 0])
    states[:, V] = np.where((elapsed >= 0) & (along < cum[-1]) & (speed > 0), speed, 0.0)
    if elapsed.shape[0] > 1:
        states[:, 3] = np.gradient(states[:, V], DT)
    return states
