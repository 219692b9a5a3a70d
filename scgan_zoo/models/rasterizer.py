"""Differentiable trajectory rasterizer of SC-GAN (paper eqs. 2-4).

Each trajectory point ``p`` (actor frame, metres) becomes one raster channel whose cell
``(row, col)`` holds the isotropic Gaussian density evaluated at the cell centre::

    delta = c - p,   c = geometry.to_actor((row, col))
    G(c; p) = exp(-|delta|^2 / (2 sigma^2)) / (2 pi sigma^2)          [1/m^2]

A density per square metre, not per pixel: for a point well inside the raster the cells sum to
about ``1 / resolution^2``. Points outside the raster are fine; their channels hold the tails.
Negligible tails (below ~1e-19 per 1D factor in float32, beyond ~9 sigma) are exactly 0, so that no
subnormal number slows the arithmetic (see `_flush_threshold`).

Gradient (eq. 4) and its signs, with ``delta = cell - point``::

    dG/dpoint = +G * delta / sigma^2      (moving the point towards a cell raises that cell)
    dG/dcell  = -G * delta / sigma^2

so ``|dG/dpoint| = |delta| exp(-|delta|^2 / (2 sigma^2)) / (2 pi sigma^4)``, largest at
``|delta| = sigma`` where it equals ``1 / (2 pi sqrt(e) sigma^3)``. The issue's figure
``1 / (sqrt(2 pi e) sigma^2)`` is the largest slope of one normalised 1D factor
``g(d) = exp(-d^2 / (2 sigma^2)) / (sqrt(2 pi) sigma)``; the 2D maximum (at ``delta = (sigma, 0)``)
is that slope times the other factor's peak ``g(0) = 1 / (sqrt(2 pi) sigma)``.

Implementation: the isotropic 2D Gaussian is separable, ``G = gx(x_row) * gy(y_col)`` with the
normalised 1D factors ``gx [..., T, H]`` and ``gy [..., T, W]`` (plain autograd: they are small), and
the grid is their outer product, a custom autograd function. Its backward reduces ``grad_out``
against the 1D factors (``grad_gx = grad_out @ gy``, ``grad_gy = gx @ grad_out``) and is itself a
differentiable function, whose backward (the WGAN-GP double backward) writes the gradient w.r.t.
``grad_out`` as one rank-2 product ``[d_gx, gx] @ [gy; d_gy]``. So no ``[..., T, H, W]`` tensor is
created besides the output and the raster-sized gradients that must flow through it, and only
``[..., T, H]`` / ``[..., T, W]`` factors (plus the incoming ``grad_out``, for the double backward) are
saved. Plain autograd of a broadcast product saves nothing big either, but its backward materialises
``grad_out * gy`` before summing, and plain autograd of a matmul outer product writes the gradient
w.r.t. ``grad_out`` as two raster-sized terms and their sum; ``benchmarks/bench_rasterizer.py``
measures the result against a naive dense implementation.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from scgan_zoo.geometry import RasterGeometry


class TrajectoryRasterizer(nn.Module):
    """Trajectory points -> one Gaussian density raster per point (no parameters).

    Args:
        geometry: the raster's pixel <-> actor-frame mapping (cell centres from
            `RasterGeometry.cell_axes`).
        sigma: standard deviation of the Gaussian, in metres.

    Shapes:
        ``forward(traj [..., T, 2]) -> [..., T, H, W]``, same dtype and device as ``traj``
        (any floating dtype; leading dimensions are optional and broadcast through).
    """

    def __init__(self, geometry: RasterGeometry, sigma: float = 2.0) -> None:
        super().__init__()
        if not isinstance(geometry, RasterGeometry):
            raise TypeError(f"TrajectoryRasterizer: geometry must be a RasterGeometry, got {type(geometry).__name__}")
        sigma = float(sigma)
        if not (math.isfinite(sigma) and sigma > 0):
            raise ValueError(f"TrajectoryRasterizer: sigma must be a finite positive number of metres, got {sigma}")
        self.geometry = geometry
        self.sigma = sigma

    def forward(self, traj: torch.Tensor) -> torch.Tensor:
        """Rasterize ``traj [..., T, 2]`` (actor-frame x, y in metres) into ``[..., T, H, W]``."""
        return _OuterProduct.apply(*self.factors(traj))

    def factors(self, traj: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The separable factors of `forward`'s grids: ``(gx [..., T, H], gy [..., T, W])`` (1/m each) with
        ``forward(traj)[..., t, h, w] == gx[..., t, h] * gy[..., t, w]``.

        A linear map of the grids can be applied to the factors instead (the SC critic's first convolution
        does so, `SceneCompliantCritic`), without writing the ``[..., T, H, W]`` grids."""
        if not isinstance(traj, torch.Tensor) or traj.ndim < 2 or traj.shape[-1] != 2:
            shape = tuple(traj.shape) if isinstance(traj, torch.Tensor) else type(traj).__name__
            raise ValueError(f"TrajectoryRasterizer: traj must be a tensor [..., T, 2], got {shape}")
        if not traj.is_floating_point():
            raise TypeError(f"TrajectoryRasterizer: traj must be floating point, got {traj.dtype}")
        # Cell axes in the input's dtype/device: x per row, y per column (the one pixel convention).
        x, y = self.geometry.cell_axes(dtype=traj.dtype, device=traj.device)
        return self._gauss_1d(x - traj[..., 0:1]), self._gauss_1d(y - traj[..., 1:2])

    def _gauss_1d(self, d: torch.Tensor) -> torch.Tensor:
        """Normalised 1D Gaussian ``exp(-d^2 / (2 sigma^2)) / (sqrt(2 pi) sigma)`` of offsets ``d``.

        Values below ``_flush_threshold`` are set to exactly 0 (see there); the gradient there is 0.
        """
        s = self.sigma
        g = torch.exp(d.square() * (-0.5 / (s * s))) * (1.0 / (math.sqrt(2.0 * math.pi) * s))
        return g.masked_fill(g < _flush_threshold(g.dtype), 0.0)

    def extra_repr(self) -> str:
        g = self.geometry
        return f"geometry=({g.height}x{g.width}, {g.resolution} m/px, origin={g.origin}), sigma={self.sigma}"


def _flush_threshold(dtype: torch.dtype) -> float:
    """Smallest 1D factor kept: ``sqrt(finfo.tiny)`` for 32/64-bit floats, ``finfo.tiny`` below that.

    Far tails underflow to subnormal numbers, which make CPU arithmetic on them many times slower
    (the backward's two reductions ran 3x slower on 300 x 300 float32 rasters). With both factors of
    a product at least ``sqrt(tiny)`` (about 1e-19 in float32, reached beyond ~9 sigma; 1e-154 in
    float64) every non-zero cell is a normal number, and the dropped mass is far below the dtype's
    resolution of the peak. 16-bit floats have too little range for that, so only their factors'
    subnormals are flushed.
    """
    info = torch.finfo(dtype)
    return math.sqrt(info.tiny) if info.bits >= 32 else info.tiny


def _same_dtype(*tensors: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """The tensors in their promoted dtype. Under autocast the forward saves bfloat16 factors while the
    incoming gradient of a backward run outside autocast is float32; the products need one dtype (autograd
    casts each returned gradient back to its input's dtype)."""
    dtype = tensors[0].dtype
    for t in tensors[1:]:
        dtype = torch.promote_types(dtype, t.dtype)
    return tuple(t.to(dtype) for t in tensors)


class _OuterProduct(torch.autograd.Function):
    """``out[..., h, w] = a[..., h] * b[..., w]`` whose backward is the differentiable `_OuterProductGrad`."""

    @staticmethod
    def forward(ctx, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        ctx.save_for_backward(a, b)
        return a.unsqueeze(-1) * b.unsqueeze(-2)

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        a, b = ctx.saved_tensors
        return _OuterProductGrad.apply(grad, a, b)


class _OuterProductGrad(torch.autograd.Function):
    """``(grad [..., H, W], a [..., H], b [..., W]) -> (grad @ b, a @ grad)``, the outer product's VJP.

    Its own backward (used by double backward) is built from differentiable ops, so higher orders
    work through plain autograd.
    """

    @staticmethod
    def forward(ctx, grad: torch.Tensor, a: torch.Tensor, b: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        grad, a, b = _same_dtype(grad, a, b)
        ctx.save_for_backward(grad, a, b)
        grad_a = (grad @ b.unsqueeze(-1)).squeeze(-1)
        grad_b = (a.unsqueeze(-2) @ grad).squeeze(-2)
        return grad_a, grad_b

    @staticmethod
    def backward(
        ctx, dgrad_a: torch.Tensor, dgrad_b: torch.Tensor
    ) -> tuple[torch.Tensor | None, torch.Tensor | None, torch.Tensor | None]:
        # Autograd materialises missing output gradients as zeros, so both are tensors here.
        grad, a, b, dgrad_a, dgrad_b = _same_dtype(*ctx.saved_tensors, dgrad_a, dgrad_b)
        need_grad, need_a, need_b = ctx.needs_input_grad
        # d/dgrad of <dgrad_a, grad @ b> + <dgrad_b, a @ grad> = dgrad_a (x) b + a (x) dgrad_b, as one
        # rank-2 product: a single raster-sized write instead of two terms and their sum.
        d_grad = torch.stack((dgrad_a, a), dim=-1) @ torch.stack((b, dgrad_b), dim=-2) if need_grad else None
        d_a = (grad @ dgrad_b.unsqueeze(-1)).squeeze(-1) if need_a else None
        d_b = (dgrad_a.unsqueeze(-2) @ grad).squeeze(-2) if need_b else None
        return d_grad, d_a, d_b
