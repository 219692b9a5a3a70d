"""What every functional metric shares: the reduction names, input checks and masks."""

from __future__ import annotations

import functools
from typing import Literal

import torch
from torch import Tensor

Point = Literal["avg", "final"]
OverSamples = Literal["mean", "min"]
Path = Literal["exact", "fast"]



@functools.lru_cache(maxsize=256)
def _scalar(value: float) -> Tensor:
    """A cached 0-dim CPU tensor (usable with tensors on any device; saves creating one per call)."""
    return torch.tensor(value)


def _check_choice(name: str, value: str, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ValueError(f"{name} must be one of {choices}, got {value!r}")


def _check_trajectories(preds: Tensor, target: Tensor | None, valid: Tensor | None) -> Tensor:
    """Validate shapes; return the boolean mask [B, T] (all True when ``valid`` is None)."""
    if not isinstance(preds, Tensor) or preds.ndim != 4 or preds.shape[-1] != 2:
        shape = tuple(preds.shape) if isinstance(preds, Tensor) else type(preds).__name__
        raise ValueError(f"preds must be a tensor [B, K, T, 2], got {shape}")
    B, K, T, _ = preds.shape
    if K < 1 or T < 1:
        raise ValueError(f"preds must have at least one sample and one timestep, got {tuple(preds.shape)}")
    if not bool(torch.isfinite(preds).all()):
        raise ValueError("preds contains NaN or infinite values")
    if target is not None and (not isinstance(target, Tensor) or tuple(target.shape) != (B, T, 2)):
        shape = tuple(target.shape) if isinstance(target, Tensor) else type(target).__name__
        raise ValueError(f"target must be [B, T, 2] = {(B, T, 2)} to match preds {tuple(preds.shape)}, got {shape}")
    if valid is None:
        return torch.ones(B, T, dtype=torch.bool, device=preds.device)
    if not isinstance(valid, Tensor) or tuple(valid.shape) != (B, T):
        shape = tuple(valid.shape) if isinstance(valid, Tensor) else type(valid).__name__
        raise ValueError(f"valid must be [B, T] = {(B, T)} to match preds {tuple(preds.shape)}, got {shape}")
    return valid.to(device=preds.device, dtype=torch.bool)


def _point_mask(valid: Tensor, point: Point) -> Tensor:
    """The evaluated timesteps [B, T]: all valid ones ("avg") or only a valid final point ("final")."""
    if point == "avg":
        return valid
    mask = torch.zeros_like(valid)
    mask[:, -1] = valid[:, -1]
    return mask


def _mean_compute(total: Tensor, count: Tensor) -> Tensor:
    """``total / count`` as float; NaN when nothing was counted."""
    return total.double() / count.double()


