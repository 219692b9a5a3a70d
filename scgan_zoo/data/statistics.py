"""What a dataset looks like to the models: kinematics, traffic, map and raster statistics of samples and scenes.

Pure numpy / shapely functions over the arrays of `scgan_zoo.data.samples.SampleBuilder` samples (actor frame at
t_c: x ahead, y to the left, metres) and over a `Scene`'s map; `benchmarks/world_gap.py` compares the synthetic
world with Argoverse 2 through them. The rules, per sample with all future points valid:

* **segment speeds** ``u_k = |p_k - p_{k-1}| / dt`` of the future points ``p_1 .. p_T`` (``p_0`` = the actor at the
  origin), ``dt`` the future spacing; **accelerations** ``(u_{k+1} - u_k) / dt``; **segment headings**
  ``h_k = atan2`` of each step, defined where the step is at least ``min_step`` metres long; **yaw rates**
  ``wrap(h_{k+1} - h_k) / dt`` and **path curvatures** ``wrap(h_{k+1} - h_k) / ((L_k + L_{k+1}) / 2)`` (1/m, left
  positive) over pairs of defined headings; the **final heading** is the last step's (0 = still along the
  actor's heading at t_c).
* **queued**: the target is slow (current speed below ``slow`` m/s) and some other actor observed at t_c is slow
  too and right ahead of it (``0 < x <= ahead`` m, ``|y| <= half_width`` m): it waits behind that one.
* **raster shares** (`scgan_zoo.render.scene_raster` colours): *drivable* = pixels that are not black (road,
  crosswalks, centrelines and the actors on them); *centreline* = pixels tinted by a lane centreline: blue
  above the smaller of red and green by more than ``CENTRELINE_TINT`` (every centreline colour has blue 255 and
  red or green at most 218, and the lines are anti-aliased, so their edge pixels blend into what is below; grey
  road, black, the crosswalk green and the red / yellow actors, faded or blended with road, never have blue
  above both); *crosswalk* = the crosswalk green.
* **region shape** of a drivable region polygon (actor frame): area (m^2), how far it reaches ahead of / behind /
  left of / right of the actor (its bounds, metres) and its number of parts.
* **lane widths**: per lane, the median distance of its left-boundary vertices to its right boundary (m);
  **lane curvature**: per lane, ``|total turn of the centreline| / its length`` (1/m).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry

from scgan_zoo.geometry import V, X, Y, wrap_angle
from scgan_zoo.render.scene_raster import CROSSWALK
from scgan_zoo.scene import Map

PERCENTILES = (5, 10, 25, 50, 75, 90, 95)
CENTRELINE_TINT = 8  # of 255: a centreline covering a pixel by 6 % (aligned) to 22 % (at 45 degrees) or more


def summary(values: Iterable[float] | np.ndarray, percentiles: Sequence[float] = PERCENTILES) -> dict[str, Any]:
    """``{"n", "mean", "p5", ..., "p95"}`` of the finite values (``mean`` and the percentiles None when none is)."""
    v = np.asarray(list(values) if not isinstance(values, np.ndarray) else values, dtype=np.float64).ravel()
    v = v[np.isfinite(v)]
    out: dict[str, Any] = {"n": int(v.size), "mean": float(v.mean()) if v.size else None}
    for p in percentiles:
        out[f"p{p:g}"] = float(np.percentile(v, p)) if v.size else None
    return out


def share(mask: np.ndarray) -> float | None:
    """Fraction of True in ``mask`` (None when it is empty)."""
    m = np.asarray(mask, dtype=bool).ravel()
    return float(m.mean()) if m.size else None


def future_kinematics(future: np.ndarray, dt: float, min_step: float = 0.5) -> dict[str, np.ndarray]:
    """Speeds, accelerations, yaw rates, curvatures and final headings of futures ``[N, T, 2]`` (see the module
    docstring): ``speeds [N, T]`` m/s, ``accelerations [N, T - 1]`` m/s^2, ``yaw_rates`` and ``curvatures``
    ``[N, T - 1]`` (rad/s, 1/m; NaN where a heading is undefined), ``final_heading [N]`` rad (NaN when the last
    step is shorter than ``min_step``)."""
    f = np.asarray(future, dtype=np.float64)
    if f.ndim != 3 or f.shape[-1] != 2:
        raise ValueError(f"future_kinematics: future must be [N, T, 2], got {f.shape}")
    pts = np.concatenate([np.zeros((f.shape[0], 1, 2)), f], axis=1)
    step = np.diff(pts, axis=1)  # [N, T, 2]
    length = np.linalg.norm(step, axis=-1)
    heading = np.where(length >= min_step, np.arctan2(step[..., 1], step[..., 0]), np.nan)
    turn = wrap_angle(np.diff(heading, axis=1))  # NaN propagates
    speeds = length / dt
    return {
        "speeds": speeds,
        "accelerations": np.diff(speeds, axis=1) / dt,
        "yaw_rates": turn / dt,
        "curvatures": turn / ((length[:, 1:] + length[:, :-1]) / 2.0),
        "final_heading": heading[:, -1],
    }


def queued(history: np.ndarray, neighbors: np.ndarray, neighbors_valid: np.ndarray, slow: float = 2.0,
           ahead: float = 15.0, half_width: float = 1.75) -> np.ndarray:
    """``[N]`` bool: the target waits behind a slow actor (see the module docstring). ``history [N, S, 6]`` and
    ``neighbors [N, M, S, 6]`` (actor frame, the current state last), ``neighbors_valid [N, M, S]``."""
    now = neighbors[:, :, -1]  # [N, M, 6]
    leader = (neighbors_valid[:, :, -1] & (now[..., X] > 0) & (now[..., X] <= ahead)
              & (np.abs(now[..., Y]) <= half_width) & (now[..., V] < slow))
    return (history[:, -1, V] < slow) & leader.any(axis=1)


def neighbour_counts(neighbors: np.ndarray, neighbors_valid: np.ndarray, radius: float | None = None) -> np.ndarray:
    """``[N]`` other actors observed at t_c (within ``radius`` metres of the target when given)."""
    ok = neighbors_valid[:, :, -1].copy()
    if radius is not None:
        ok &= np.hypot(neighbors[:, :, -1, X], neighbors[:, :, -1, Y]) <= radius
    return ok.sum(axis=1)


def raster_shares(raster: np.ndarray) -> dict[str, float]:
    """Drivable, centreline and crosswalk pixel shares of one scene raster ``[H, W, 3]`` uint8."""
    r = np.asarray(raster)
    if r.ndim != 3 or r.shape[-1] != 3:
        raise ValueError(f"raster_shares: raster must be [H, W, 3], got {r.shape}")
    return {
        "drivable": float(r.any(axis=-1).mean()),
        "centreline": float((r[..., 2].astype(np.int16) > r[..., :2].min(axis=-1).astype(np.int16) + CENTRELINE_TINT).mean()),
        "crosswalk": float((r == np.array(CROSSWALK, dtype=r.dtype)).all(axis=-1).mean()),
    }


def region_shape(region: BaseGeometry | None) -> dict[str, float]:
    """Area (m^2), reach ``ahead`` / ``behind`` / ``left`` / ``right`` of the actor (m, from the bounds; 0 where the
    region does not extend to that side) and number of ``parts`` of a drivable region (actor frame); an empty or
    missing region gives zeros."""
    if region is None or region.is_empty:
        return {"area": 0.0, "ahead": 0.0, "behind": 0.0, "left": 0.0, "right": 0.0, "parts": 0.0}
    x0, y0, x1, y1 = region.bounds
    parts = len(region.geoms) if hasattr(region, "geoms") else 1
    return {"area": float(region.area), "ahead": max(0.0, x1), "behind": max(0.0, -x0), "left": max(0.0, y1),
            "right": max(0.0, -y0), "parts": float(parts)}


def lane_widths(lanes: Map | Iterable[Any], lane_type: str | None = "VEHICLE",
                intersection: bool | None = False) -> np.ndarray:
    """Per lane (of ``lane_type``; ``intersection`` False: only lanes outside intersections, None: all), the
    median distance (m) of its left-boundary vertices to its right boundary."""
    out = []
    for lane in _lanes(lanes, lane_type, intersection):
        if len(lane.left_boundary) < 1 or len(lane.right_boundary) < 2:
            continue
        d = shapely.distance(shapely.points(lane.left_boundary), shapely.LineString(lane.right_boundary))
        out.append(float(np.median(d)))
    return np.asarray(out)


def lane_curvatures(lanes: Map | Iterable[Any], lane_type: str | None = "VEHICLE",
                    intersection: bool | None = False) -> np.ndarray:
    """Per lane (selected as in `lane_widths`), ``|sum of the centreline's turning angles| / its length`` (1/m)."""
    out = []
    for lane in _lanes(lanes, lane_type, intersection):
        c = np.asarray(lane.centerline, dtype=np.float64)
        step = np.diff(c, axis=0)
        keep = np.linalg.norm(step, axis=1) > 1e-6
        step = step[keep]
        length = float(np.linalg.norm(step, axis=1).sum())
        if len(step) < 1 or length <= 0:
            continue
        turn = wrap_angle(np.diff(np.arctan2(step[:, 1], step[:, 0]))).sum() if len(step) > 1 else 0.0
        out.append(abs(float(turn)) / length)
    return np.asarray(out)


def _lanes(lanes: Map | Iterable[Any], lane_type: str | None, intersection: bool | None) -> list[Any]:
    items = lanes.lanes.values() if isinstance(lanes, Map) else lanes
    return [ln for ln in items if (lane_type is None or ln.lane_type == lane_type)
            and (intersection is None or bool(ln.is_intersection) == intersection)]
