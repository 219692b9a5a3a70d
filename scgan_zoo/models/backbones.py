"""Encoders shared by the generator and the critics.

* `TimmEncoder`: a timm CNN by name (``mobilenetv2_100`` in the paper), last feature map, global
  average pooled to a vector. Never downloads weights (``pretrained=False``). With
  ``norm="layer"`` every BatchNorm is replaced by a one-group GroupNorm (LayerNorm over C, H, W of
  each sample), which critics need: BatchNorm couples the samples of a batch and breaks the
  per-sample WGAN gradient penalty.
* `DCGANEncoder`: the fully convolutional DCGAN-style stack (4x4 convs with stride 2, LeakyReLU 0.2,
  channels doubling per block).
* `history_features`: the flattened past-state vector, each entry divided by its fixed scale in
  `STATE_SCALES` (so every model sees O(1) inputs whatever the units), invalid steps zeroed, plus
  validity flags.
* `FullMapHead` and `receptive_field`: a DCGAN discriminator's last layer (one convolution over the
  whole final feature map) and the receptive field of a convolution chain, in input pixels.
"""

from __future__ import annotations

from typing import Any, Literal

import timm
import torch
from timm.layers import BatchNormAct2d
from torch import nn
from torch.nn import functional as F

Norm2d = Literal["none", "layer", "instance"]

STATE_SCALES: tuple[float, ...] = (10.0, 10.0, 10.0, 3.0, 1.0, 0.5)
"""Fixed input scales of the state entries ``[x, y, v, a, heading, heading_rate]``: 10 m, 10 m,
10 m/s, 3 m/s^2, 1 rad, 0.5 rad/s (typical magnitudes of urban vehicle motion over 0.4 s of history).
Every zoo network divides states by these before its first layer, and trajectory coordinates by
``POSITION_SCALE``, so that raw units (speeds of ~10 m/s next to image features of ~0.1) never set a
network's sensitivity. Fixed rather than fitted, so a checkpoint means the same on every dataset."""
POSITION_SCALE: float = STATE_SCALES[0]


def history_features(history: torch.Tensor, history_valid: torch.Tensor) -> torch.Tensor:
    """Past states ``[B, S, D]`` and flags ``[B, S]`` -> ``[B, S * D + S]``, scaled by `STATE_SCALES`.

    Invalid steps are zeroed so padding values never reach a model; the flags tell a zeroed
    observation from a real one at the origin. States with ``D != len(STATE_SCALES)`` entries are
    scaled by ``POSITION_SCALE`` throughout.
    """
    if history.dim() != 3 or history_valid.shape != history.shape[:2]:
        raise ValueError(
            f"history must be [B, S, D] and history_valid [B, S], got "
            f"{tuple(history.shape)} and {tuple(history_valid.shape)}"
        )
    valid = history_valid.to(history.dtype)
    return torch.cat(((scale_states(history) * valid[..., None]).flatten(1), valid), dim=1)


def scale_states(states: torch.Tensor) -> torch.Tensor:
    """``states [..., D]`` divided by `STATE_SCALES` (``POSITION_SCALE`` if ``D`` is not 6)."""
    D = states.shape[-1]
    if D != len(STATE_SCALES):
        return states / POSITION_SCALE
    return states / states.new_tensor(STATE_SCALES)


def history_feature_dim(history_steps: int, state_dim: int) -> int:
    """Length of the vector `history_features` returns."""
    return history_steps * state_dim + history_steps


def replace_batchnorm(module: nn.Module) -> nn.Module:
    """Replace every 2D BatchNorm in ``module`` (in place) by ``GroupNorm(1, C)``; returns ``module``.

    timm's fused ``BatchNormAct2d`` (norm + dropout + activation) becomes
    ``Sequential(GroupNorm, drop, act)`` so the activation is kept.
    """
    for name, child in module.named_children():
        if isinstance(child, BatchNormAct2d):
            norm = nn.GroupNorm(1, child.num_features, eps=child.eps, affine=child.affine)
            setattr(module, name, nn.Sequential(norm, child.drop, child.act))
        elif isinstance(child, nn.BatchNorm2d):
            setattr(module, name, nn.GroupNorm(1, child.num_features, eps=child.eps, affine=child.affine))
        elif isinstance(child, nn.modules.batchnorm._BatchNorm):
            raise TypeError(f"replace_batchnorm: unsupported {type(child).__name__} at {name!r}")
        else:
            replace_batchnorm(child)
    return module


class _HardSigmoid(nn.Module):
    """``relu6(x + 3) / 6`` via hardtanh, whose double backward PyTorch implements."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.hardtanh(x + 3.0, 0.0, 6.0) / 6.0


class _HardSwish(nn.Module):
    """``x * relu6(x + 3) / 6`` via hardtanh, whose double backward PyTorch implements."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x * F.hardtanh(x + 3.0, 0.0, 6.0) / 6.0


def make_double_differentiable(module: nn.Module) -> nn.Module:
    """Replace (in place) activations without a double backward in PyTorch (``nn.Hardsigmoid``,
    ``nn.Hardswish``, used by MobileNetV3) by the same functions written with hardtanh."""
    for name, child in module.named_children():
        if isinstance(child, nn.Hardsigmoid):
            setattr(module, name, _HardSigmoid())
        elif isinstance(child, nn.Hardswish):
            setattr(module, name, _HardSwish())
        else:
            make_double_differentiable(child)
    return module


class TimmEncoder(nn.Module):
    """A timm backbone's last feature map, global-average pooled: ``[B, C, H, W] -> [B, out_features]``.

    The encoders' interface (`DCGANEncoder` has it too): ``forward_features(x)`` is the last feature map
    ``[B, out_features, h, w]``, ``forward(x)`` its global average ``[B, out_features]``, and
    ``feature_map_size((H, W))`` is ``(h, w)``.

    Args:
        name: timm model name, e.g. ``mobilenetv2_100`` (paper), ``mobilenetv2_050``,
            ``mobilenetv3_small_050`` (tiny, for tests); the width multiplier is part of the name.
        in_chans: input channels.
        norm: ``"batch"`` keeps timm's BatchNorm; ``"layer"`` swaps it for ``GroupNorm(1, C)``.
        timm_kwargs: extra keyword arguments for ``timm.create_model`` (e.g. ``drop_rate``).
        double_backward: make the network twice differentiable (`make_double_differentiable`),
            as a WGAN-GP critic must be.
    """

    def __init__(
        self,
        name: str = "mobilenetv2_100",
        in_chans: int = 3,
        norm: Literal["batch", "layer"] = "batch",
        timm_kwargs: dict[str, Any] | None = None,
        double_backward: bool = False,
    ) -> None:
        super().__init__()
        if norm not in ("batch", "layer"):
            raise ValueError(f"TimmEncoder: norm must be 'batch' or 'layer', got {norm!r}")
        try:
            self.body = timm.create_model(
                name, pretrained=False, features_only=True, out_indices=(-1,), in_chans=in_chans,
                **(timm_kwargs or {}),
            )
        except RuntimeError as e:  # timm raises RuntimeError for unknown names
            raise ValueError(f"TimmEncoder: cannot build timm backbone {name!r}: {e}") from e
        if norm == "layer":
            replace_batchnorm(self.body)
        if double_backward:
            make_double_differentiable(self.body)
        self.name = name
        self.in_chans = in_chans
        self.out_features: int = self.body.feature_info.channels()[-1]

    def forward_features(self, x: torch.Tensor) -> torch.Tensor:
        """``x [B, in_chans, H, W]`` -> the last feature map ``[B, out_features, h, w]``."""
        return self.body(x)[-1]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``x [B, in_chans, H, W]`` -> ``[B, out_features]``."""
        return self.forward_features(x).mean(dim=(2, 3))

    def feature_map_size(self, size: tuple[int, int]) -> tuple[int, int]:
        """``(h, w)`` of the last feature map for an input of ``size`` = ``(H, W)`` (one dry run, in eval
        mode so that BatchNorm statistics are left alone)."""
        training = self.training
        self.eval()
        try:
            with torch.no_grad():
                out = self.forward_features(torch.zeros(1, self.in_chans, *size))
        finally:
            self.train(training)
        return int(out.shape[-2]), int(out.shape[-1])


def _norm2d(kind: Norm2d, channels: int) -> nn.Module:
    if kind == "none":
        return nn.Identity()
    if kind == "layer":
        return nn.GroupNorm(1, channels)
    if kind == "instance":
        return nn.InstanceNorm2d(channels, affine=True)
    raise ValueError(f"norm must be 'none', 'layer' or 'instance', got {kind!r}")


class DCGANEncoder(nn.Module):
    """DCGAN-style conv stack: ``num_blocks`` x [Conv 4x4 stride 2 pad 1, norm, LeakyReLU(0.2)].

    Block ``i`` has ``base_channels * 2**i`` output channels; each block halves H and W. As in
    DCGAN the first block has no normalization unless ``norm_first`` (set it when the stack
    continues another one). ``norm`` is per sample (never BatchNorm):
    ``"layer"`` = ``GroupNorm(1, C)``, ``"instance"`` = ``InstanceNorm2d(affine=True)``, or ``"none"``.

    ``forward_features`` returns the last feature map ``[B, out_features, H / 2**n, W / 2**n]``,
    ``forward`` its global average ``[B, out_features]`` (the interface of `TimmEncoder`).
    """

    def __init__(
        self, in_chans: int, base_channels: int = 32, num_blocks: int = 4, norm: Norm2d = "layer", norm_first: bool = False
    ) -> None:
        super().__init__()
        if num_blocks < 1 or base_channels < 1:
            raise ValueError(f"DCGANEncoder: need num_blocks >= 1 and base_channels >= 1, got {num_blocks}, {base_channels}")
        _norm2d(norm, 1)  # validate early
        layers: list[nn.Module] = []
        ch_in = in_chans
        for i in range(num_blocks):
            ch_out = base_channels * 2**i
            layers += [
                nn.Conv2d(ch_in, ch_out, kernel_size=4, stride=2, padding=1),
                _norm2d(norm, ch_out) if i > 0 or norm_first else nn.Identity(),
                nn.LeakyReLU(0.2),
            ]
            ch_in = ch_out
        self.blocks = nn.Sequential(*layers)
        self.out_features = ch_in

    def forward_features(self, x: torch.Tensor) -> torch.Tensor:
        return self.blocks(x)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.blocks(x).mean(dim=(2, 3))

    def feature_map_size(self, size: tuple[int, int]) -> tuple[int, int]:
        """``(h, w)`` of the last feature map for an input of ``size`` = ``(H, W)``."""
        h, w = size
        for m in self.blocks:
            if isinstance(m, nn.Conv2d):
                h = conv_output_size(h, m.kernel_size[0], m.stride[0], m.padding[0])
                w = conv_output_size(w, m.kernel_size[1], m.stride[1], m.padding[1])
        return h, w


class FullMapHead(nn.Module):
    """The last layer of a DCGAN discriminator: one convolution whose kernel is the whole feature map.

    ``[B, C, h, w] -> [B, out_features]``. Unlike global average pooling, every output sees every
    position of the map (and so the whole input image): a critic can relate a point 30 m ahead to
    the lane the actor is in. ``map_size`` is the ``(h, w)`` the stack before it produces.
    """

    def __init__(self, channels: int, map_size: tuple[int, int], out_features: int) -> None:
        super().__init__()
        h, w = (int(v) for v in map_size)
        if h < 1 or w < 1:
            raise ValueError(f"FullMapHead: the feature map is empty ({h} x {w}); the input raster is too small")
        self.map_size = (h, w)
        self.conv = nn.Conv2d(channels, out_features, kernel_size=(h, w))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if tuple(x.shape[2:]) != self.map_size:
            raise ValueError(f"FullMapHead: expected a {self.map_size} feature map, got {tuple(x.shape[2:])}")
        return self.conv(x).flatten(1)


def conv_output_size(size: int, kernel: int, stride: int, padding: int, dilation: int = 1) -> int:
    """Output length of a convolution along one axis (PyTorch's formula)."""
    return (size + 2 * padding - dilation * (kernel - 1) - 1) // stride + 1


def receptive_field(*modules: nn.Module) -> tuple[int, int]:
    """Theoretical receptive field ``(rows, cols)`` in input pixels of the last layer of a conv chain.

    Walks every ``nn.Conv2d`` of ``modules`` in registration order (the order of a sequential stack,
    such as the DCGAN encoders and timm's MobileNets, whose residual branches add no convolution) with
    ``r += (k - 1) * dilation * j`` and ``j *= stride``, ``j`` the accumulated stride. Pooling
    layers are not counted, so use it on chains without them. A network with parallel conv branches
    would be over-estimated.
    """
    r, j = [1, 1], [1, 1]
    for module in modules:
        for m in module.modules():
            if isinstance(m, nn.Conv2d):
                for a in (0, 1):
                    r[a] += (m.kernel_size[a] - 1) * m.dilation[a] * j[a]
                    j[a] *= m.stride[a]
    return r[0], r[1]
