"""WGAN critics of the zoo: ``critic(batch, traj [B, T, 2]) -> score [B]``.

Every critic returns one unbounded Wasserstein score per sample and is twice differentiable
w.r.t. ``traj`` (the WGAN-GP penalty differentiates the gradient norm). None uses BatchNorm, which
would couple the samples of a batch and break the per-sample gradient penalty; the normalization
each one uses is stated in its docstring.

* `SceneCompliantCritic` (SC-GAN): the trajectory is rasterized (`TrajectoryRasterizer`) and
  stacked with the scene raster, the past states are fused in 2D, and a CNN scores the stack.
* `TrajectoryCritic` (baselines): the past states and the trajectory encoded by an MLP or an LSTM,
  optionally concatenated with a CNN feature vector of the scene raster.

Both split a call into ``condition(batch)`` (what does not depend on the trajectory) and ``score(condition,
traj)``, so a training step computes the batch's part once for its real, fake and interpolated trajectories
(`critic_scorer`); ``forward`` is the two in one and gives the same scores to float rounding.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any, Literal

import torch
from torch import nn
from torch.nn import functional as F

from scgan_zoo.batch import Batch
from scgan_zoo.geometry import RasterGeometry
from scgan_zoo.models.backbones import (
    POSITION_SCALE,
    DCGANEncoder,
    FullMapHead,
    Norm2d,
    TimmEncoder,
    history_feature_dim,
    history_features,
    receptive_field,
    scale_states,
)
from scgan_zoo.models.layers import PlainLSTM, mlp
from scgan_zoo.models.rasterizer import TrajectoryRasterizer
from scgan_zoo.schema import FUTURE_STEPS, HISTORY_STEPS, STATE_DIM

Head = Literal["full", "pool"]


def _check_traj(name: str, traj: torch.Tensor, batch: Batch, future_steps: int) -> None:
    B = len(batch)
    if traj.dim() != 3 or traj.shape != (B, future_steps, 2):
        raise ValueError(f"{name}: traj must be [B={B}, T={future_steps}, 2], got {tuple(traj.shape)}")


def _check_scored(name: str, traj: torch.Tensor, batch_size: int, future_steps: int) -> None:
    """``traj`` must be ``[..., B, T, 2]`` for `score` (any leading dimensions)."""
    if traj.dim() < 3 or tuple(traj.shape[-3:]) != (batch_size, future_steps, 2):
        raise ValueError(f"{name}: traj must be [..., B={batch_size}, T={future_steps}, 2], got {tuple(traj.shape)}")


def critic_scorer(critic: nn.Module, batch: Batch) -> Callable[[torch.Tensor], torch.Tensor]:
    """``traj [..., B, T, 2] -> scores [..., B]`` of ``critic`` on one batch.

    A critic with ``condition(batch)`` and ``score(condition, traj)`` (the zoo's) computes what does not depend
    on the trajectory once here, and scores any number of trajectory sets against it in one call; the scores
    equal ``critic(batch, traj)`` for each set (the critics have no coupling between samples). Any other critic
    is called once per set. Keep the scorer for the calls of one step only: the condition holds activations
    (and their autograd graph) of the critic's current weights.
    """
    if hasattr(critic, "condition") and hasattr(critic, "score"):
        cond = critic.condition(batch)
        return lambda traj: critic.score(cond, traj)

    def each(traj: torch.Tensor) -> torch.Tensor:
        if traj.dim() == 3:
            return critic(batch, traj)
        return torch.stack([critic(batch, t) for t in traj.flatten(0, -4)]).reshape(traj.shape[:-2])

    return each


def _scene_raster(name: str, batch: Batch, channels: int, hw: tuple[int, int] | None) -> torch.Tensor:
    """``batch.raster`` as float in [0, 1] (`Batch.scene_raster`), checked against the channels and (unless
    None) the size the critic was built for."""
    raster = batch.scene_raster(by=name)
    if raster.shape[1] != channels or (hw is not None and tuple(raster.shape[2:]) != hw):
        want = f"[B, {channels}, {hw[0]}, {hw[1]}]" if hw else f"[B, {channels}, H, W]"
        raise ValueError(f"{name}: Batch.raster must be {want}, got {tuple(raster.shape)}")
    return raster


class SceneCompliantCritic(nn.Module):
    """The SC-GAN critic: scene raster + differentiable trajectory raster + past states -> score.

    Input stack ``[B, C, H, W]``: the scene raster (``raster_channels``, dropped with
    ``use_scene=False``) and the trajectory's occupancy grids from `TrajectoryRasterizer`, one per
    future point (``occupancy="per_step"``, T channels) or their pixel-wise maximum
    (``occupancy="max"``, 1 channel, blind to the order of the points). The Gaussian densities
    (1/m^2) are multiplied by ``2 pi sigma^2`` so a grid peaks at 1 on its point, like the raster's
    [0, 1] range.

    Past states (Chou et al. 2018): the flattened history (invalid steps zeroed, plus flags) is
    mapped by a linear layer to ``state_channels`` features, tiled over the spatial grid and
    concatenated as channels. With ``encoder="dcgan"`` they join *after the first conv block*, at
    half resolution (4x fewer pixels than at the input, where the first conv is the most
    expensive); with ``encoder="mobilenet"`` at the input, since a timm backbone has no hook between
    blocks.

    Encoders: ``"dcgan"``: ``num_blocks`` DCGAN blocks (4x4 conv stride 2, LeakyReLU 0.2, channels
    ``base_channels * 2**i``; blocks after the first normalized by ``norm``: ``"layer"`` =
    GroupNorm(1, C), ``"instance"``, or ``"none"``). ``"mobilenet"``: the timm backbone
    ``backbone`` with ``in_chans`` = input stack + ``state_channels``, every BatchNorm replaced by
    GroupNorm(1, C) and hard activations made twice differentiable. ``head="full"`` (default, as a
    DCGAN discriminator) scores the last feature map with one convolution over the whole of it, so the
    score can relate every part of the raster to every other (`receptive_field` covers the raster);
    ``head="pool"`` averages the map globally and applies a linear layer (each pooled feature then sees
    only its own receptive field: ~94 px = 19 m for five DCGAN blocks at 0.2 m/px).

    Input scales: the past states are divided by `STATE_SCALES` before the embedding, and the stem's
    features are normalized per sample (GroupNorm(1, C)) before the state channels join, so neither the
    state units nor the raster's contrast decide how much the trajectory's channels count in the
    normalization that follows.

    ``geometry`` is the scene raster's `RasterGeometry` (default: the paper's 300 x 300 at 0.2 m/px,
    origin (50, 150)); ``sigma`` the Gaussian's standard deviation in metres.

    ``forward(batch, traj [B, T, 2]) -> [B]``.
    """

    def __init__(
        self,
        geometry: RasterGeometry | None = None,
        sigma: float = 2.0,
        occupancy: Literal["per_step", "max"] = "per_step",
        use_scene: bool = True,
        encoder: Literal["dcgan", "mobilenet"] = "dcgan",
        base_channels: int = 32,
        num_blocks: int = 5,
        norm: Norm2d = "layer",
        state_channels: int = 16,
        backbone: str = "mobilenetv2_100",
        backbone_kwargs: dict[str, Any] | None = None,
        raster_channels: int = 3,
        head: Head = "full",
        future_steps: int = FUTURE_STEPS,
        history_steps: int = HISTORY_STEPS,
        state_dim: int = STATE_DIM,
        future_stride: int = 1,
    ) -> None:
        super().__init__()
        if future_stride < 1 or future_steps % future_stride:
            raise ValueError(
                f"SceneCompliantCritic: future_stride must be >= 1 and divide future_steps ({future_steps}) so the "
                f"last point is seen, got {future_stride}"
            )
        if head not in ("full", "pool"):
            raise ValueError(f"SceneCompliantCritic: head must be 'full' or 'pool', got {head!r}")
        if occupancy not in ("per_step", "max"):
            raise ValueError(f"SceneCompliantCritic: occupancy must be 'per_step' or 'max', got {occupancy!r}")
        if encoder not in ("dcgan", "mobilenet"):
            raise ValueError(f"SceneCompliantCritic: encoder must be 'dcgan' or 'mobilenet', got {encoder!r}")
        if encoder == "dcgan" and num_blocks < 2:
            raise ValueError(f"SceneCompliantCritic: the dcgan encoder needs num_blocks >= 2, got {num_blocks}")
        if state_channels < 1:
            raise ValueError(f"SceneCompliantCritic: state_channels must be >= 1, got {state_channels}")
        geometry = RasterGeometry() if geometry is None else geometry
        self.geometry = geometry
        self.occupancy = occupancy
        self.use_scene = use_scene
        self.encoder_type = encoder
        self.raster_channels = raster_channels
        self.future_steps = future_steps
        self.future_stride = future_stride
        self.seen_steps = future_steps // future_stride
        self.rasterizer = TrajectoryRasterizer(geometry, sigma=sigma)
        self.occupancy_scale = 2.0 * math.pi * sigma**2  # Gaussian density peak -> 1
        self.state_embed = nn.Linear(history_feature_dim(history_steps, state_dim), state_channels)
        in_chans = (raster_channels if use_scene else 0) + (self.seen_steps if occupancy == "per_step" else 1)
        self.in_chans = in_chans
        hw = (geometry.height, geometry.width)
        if encoder == "dcgan":
            self.stem = DCGANEncoder(in_chans, base_channels, num_blocks=1)
            self.stem_norm = nn.GroupNorm(1, base_channels)
            self.body = DCGANEncoder(base_channels + state_channels, base_channels * 2, num_blocks - 1, norm, norm_first=True)
            hw = self.stem.feature_map_size(hw)
        else:
            self.stem = None
            self.stem_norm = None
            self.body = TimmEncoder(
                backbone, in_chans + state_channels, norm="layer", timm_kwargs=backbone_kwargs, double_backward=True
            )
        out = self.body.out_features
        map_size = self.body.feature_map_size(hw)
        self.head_type = head
        self.head = FullMapHead(out, map_size, 1) if head == "full" else nn.Linear(out, 1)

    def receptive_field(self) -> tuple[int, int]:
        """Receptive field ``(rows, cols)`` in raster pixels of the score (see `receptive_field`);
        with ``head="pool"`` that of each pooled feature."""
        parts = [m for m in (self.stem, self.body) if m is not None]
        return receptive_field(*parts, self.head)

    def input_stack(self, batch: Batch, traj: torch.Tensor) -> torch.Tensor:
        """The image the CNN sees before the states are fused: ``[B, in_chans, H, W]``; the trajectory's
        points ``future_stride - 1, 2 future_stride - 1, ..., T - 1`` are rasterized. (The ``dcgan`` encoder
        never writes it: `condition`.)"""
        raster = None
        if self.use_scene:
            raster = _scene_raster(type(self).__name__, batch, self.raster_channels, (self.geometry.height, self.geometry.width))
        return self.input_stack_from(raster, traj)

    def input_stack_from(self, raster: torch.Tensor | None, traj: torch.Tensor) -> torch.Tensor:
        """`input_stack` from the scene raster ``[N, C, H, W]`` (None without ``use_scene``) and ``traj
        [N, T, 2]``."""
        seen = traj[:, self.future_stride - 1 :: self.future_stride]
        occ = self.rasterizer(seen) * self.occupancy_scale  # [N, T / future_stride, H, W]
        if self.occupancy == "max":
            occ = occ.amax(dim=1, keepdim=True)
        if raster is None:
            return occ
        return torch.cat((raster.to(occ.dtype), occ), dim=1)

    def forward(self, batch: Batch, traj: torch.Tensor) -> torch.Tensor:
        """Scores ``[B]`` of trajectories ``traj [B, T, 2]`` (actor frame, metres) given ``batch``.

        Reads ``batch.history``, ``batch.history_valid`` and (``use_scene``) ``batch.raster``."""
        _check_traj(type(self).__name__, traj, batch, self.future_steps)
        return self.score(self.condition(batch), traj)

    def condition(self, batch: Batch) -> dict[str, torch.Tensor]:
        """The batch's part of the score, independent of the trajectory (`score` takes it; `critic_scorer`).

        The first two convolutions of the ``dcgan`` encoder are linear in their stacked inputs, so each splits
        into a sum over its input channels: ``stem(cat[scene, grids]) = conv_scene(scene) + conv_grids(grids)``
        (+ bias) and ``body_0(cat[x, tiled states]) = conv_x(x) + conv_states(tiled states)``. The scene's and
        the states' terms are computed here, once per batch: ``{"scene": [B | 1, C_stem, h, w],
        "states": [B, C_body, h', w']}``, biases included. The ``mobilenet`` encoder keeps the stacked input:
        ``{"raster": [B, C, H, W] (use_scene), "states": [B, state_channels]}``.
        """
        history = batch.require("history", "history_valid", by=type(self).__name__)
        states = self.state_embed(history_features(*history).to(self.state_embed.weight.dtype))
        raster = None
        if self.use_scene:
            hw = (self.geometry.height, self.geometry.width)
            raster = _scene_raster(type(self).__name__, batch, self.raster_channels, hw).to(states.dtype)
        if self.stem is None:
            return {"states": states} if raster is None else {"states": states, "raster": raster}
        conv = self.stem.blocks[0]
        if raster is None:
            scene = conv.bias[None, :, None, None]
        else:
            scene = F.conv2d(raster, conv.weight[:, : self.raster_channels], conv.bias, conv.stride, conv.padding)
        return {"scene": scene, "states": self._tiled_states_term(states)}

    def _tiled_states_term(self, states: torch.Tensor) -> torch.Tensor:
        """``body_0``'s output for the states tiled over the stem's map (+ its bias): ``[B, C_body, h', w']``.

        A tiled state is constant over the map, so the convolution is ``sum_s states[b, s] * R[s]`` with ``R[s]``
        the convolution of a map of ones by the kernel of state channel ``s`` (it differs from the kernel's sum
        only where the padding cuts the window): one small convolution of one map instead of one per sample."""
        conv = self.body.blocks[0]
        base, S = self.stem_norm.num_channels, states.shape[1]
        kernel = conv.weight[:, base:]  # [C_body, S, k, k]
        ones = kernel.new_ones(1, 1, *self.stem.feature_map_size((self.geometry.height, self.geometry.width)))
        r = F.conv2d(ones, kernel.reshape(-1, 1, *kernel.shape[2:]), None, conv.stride, conv.padding)
        r = r.view(conv.out_channels, S, *r.shape[2:])
        return torch.einsum("bs,csij->bcij", states, r) + conv.bias[None, :, None, None]

    def _grid_term(self, traj: torch.Tensor) -> torch.Tensor:
        """The stem convolution of the trajectory's occupancy grids (no bias): ``traj [..., T, 2]`` ->
        ``[..., C_stem, h, w]``.

        Per-step grids are rank one (`TrajectoryRasterizer.factors`: ``gx (x) gy``), and so is their zero
        padding, so ``sum_{t,u,v} W[c, t, u, v] gx_pad[t, s i + u] gy_pad[t, s j + v]`` is two small contractions
        over the windows of the 1D factors: ~``k / 4`` of the convolution's multiplications for a ``k x k``
        kernel over T channels, and no ``[..., T, H, W]`` grid. The max-aggregated grid is not rank one: it is
        rasterized and convolved."""
        conv = self.stem.blocks[0]
        weight = conv.weight[:, self.in_chans - (self.seen_steps if self.occupancy == "per_step" else 1) :]
        seen = traj[..., self.future_stride - 1 :: self.future_stride, :]
        if self.occupancy == "max":
            occ = (self.rasterizer(seen) * self.occupancy_scale).amax(dim=-3, keepdim=True)
            out = F.conv2d(occ.flatten(0, -4), weight, None, conv.stride, conv.padding)
            return out.view(*occ.shape[:-3], *out.shape[1:])
        (kh, kw), (sh, sw), (ph, pw) = conv.kernel_size, conv.stride, conv.padding
        gx, gy = self.rasterizer.factors(seen)
        gx = F.pad(gx, (ph, ph)).unfold(-1, kh, sh)  # [..., T, h, kh]: the windows of the padded rows
        gy = F.pad(gy, (pw, pw)).unfold(-1, kw, sw)  # [..., T, w, kw]
        a = torch.einsum("ctuv,...tjv->...ctuj", weight * self.occupancy_scale, gy)
        return torch.einsum("...tiu,...ctuj->...cij", gx, a)

    def score(self, cond: dict[str, torch.Tensor], traj: torch.Tensor) -> torch.Tensor:
        """Scores ``[..., B]`` of ``traj [..., B, T, 2]`` against a batch's `condition`; each set of ``B``
        trajectories gets ``forward``'s scores (to float rounding)."""
        B = cond["states"].shape[0]
        _check_scored(type(self).__name__, traj, B, self.future_steps)
        lead = traj.shape[:-3]
        if self.stem is None:
            raster = cond.get("raster")
            if raster is not None:
                raster = raster.expand(*lead, *raster.shape).flatten(0, -4)
            x = self.input_stack_from(raster, traj.flatten(0, -3))
            states = cond["states"].expand(*lead, -1, -1).flatten(0, -2)
            x = torch.cat((x, states[:, :, None, None].expand(-1, -1, *x.shape[2:])), dim=1)
            feats = self.body.forward_features(x)
        else:
            x = (cond["scene"] + self._grid_term(traj)).flatten(0, -4)  # [N B, C_stem, h, w]
            x = self.stem_norm(self.stem.blocks[1:](x))
            conv = self.body.blocks[0]
            x = F.conv2d(x, conv.weight[:, : self.stem_norm.num_channels], None, conv.stride, conv.padding)
            x = (x.view(*lead, *cond["states"].shape[:2], *x.shape[2:]) + cond["states"]).flatten(0, -4)
            feats = self.body.blocks[1:](x)
        if self.head_type == "pool":
            feats = feats.mean(dim=(2, 3))
        return self.head(feats).reshape(*lead, B)


class TrajectoryCritic(nn.Module):
    """Baseline critics: (past states, trajectory) [+ scene feature vector] -> score.

    ``trajectory_encoder="mlp"``: the flattened history (invalid steps zeroed, plus flags) and the
    flattened trajectory go through an MLP (``hidden``). ``"lstm"``: the past + future trajectory as
    one sequence of ``history_steps + T`` steps, each ``[state (6; future steps: x, y, zeros),
    valid, is_future]``, through a `PlainLSTM` (``lstm_hidden``); its last hidden state is the
    embedding (Sophie / MATF / Social-BiGAT style).

    ``use_scene=True`` concatenates a CNN feature vector of the scene raster (Social-BiGAT style):
    ``scene_encoder="dcgan"`` is a `DCGANEncoder` (``scene_base_channels``, ``scene_num_blocks``,
    ``norm``), any other value a timm backbone by name with BatchNorm replaced by GroupNorm(1, C)
    (and hard activations made twice differentiable);
    reduced to a vector by a `FullMapHead` over the whole last feature map (``scene_head="full"``,
    default; LeakyReLU after it) or by global average pooling (``"pool"``). ``geometry`` is the raster's
    (default: the paper's); only its size is used.

    Trajectory coordinates are divided by ``POSITION_SCALE`` and past states by `STATE_SCALES`, the
    same input scales as every zoo network.

    A head MLP (``head_hidden``, LeakyReLU 0.2, no normalization) maps the concatenation to the
    score. ``forward(batch, traj [B, T, 2]) -> [B]``.
    """

    def __init__(
        self,
        trajectory_encoder: Literal["mlp", "lstm"] = "mlp",
        use_scene: bool = False,
        hidden: Sequence[int] = (256, 256),
        lstm_hidden: int = 128,
        head_hidden: Sequence[int] = (128,),
        scene_encoder: str = "dcgan",
        scene_base_channels: int = 16,
        scene_num_blocks: int = 5,
        norm: Norm2d = "layer",
        scene_backbone_kwargs: dict[str, Any] | None = None,
        raster_channels: int = 3,
        geometry: RasterGeometry | None = None,
        scene_head: Head = "full",
        future_steps: int = FUTURE_STEPS,
        history_steps: int = HISTORY_STEPS,
        state_dim: int = STATE_DIM,
    ) -> None:
        super().__init__()
        if scene_head not in ("full", "pool"):
            raise ValueError(f"TrajectoryCritic: scene_head must be 'full' or 'pool', got {scene_head!r}")
        self.geometry = RasterGeometry() if geometry is None else geometry
        self.scene_head_type = scene_head
        if trajectory_encoder not in ("mlp", "lstm"):
            raise ValueError(f"TrajectoryCritic: trajectory_encoder must be 'mlp' or 'lstm', got {trajectory_encoder!r}")
        self.trajectory_encoder = trajectory_encoder
        self.use_scene = use_scene
        self.raster_channels = raster_channels
        self.future_steps = future_steps
        self.state_dim = state_dim
        if trajectory_encoder == "mlp":
            if not hidden:
                raise ValueError("TrajectoryCritic: hidden needs at least one size for the mlp encoder")
            self.encoder: nn.Module = mlp(history_feature_dim(history_steps, state_dim) + future_steps * 2, hidden)
            embed = hidden[-1]
        else:
            self.encoder = PlainLSTM(state_dim + 2, lstm_hidden)
            embed = lstm_hidden
        self.scene_net: nn.Module | None = None
        self.scene_head: nn.Module | None = None
        if use_scene:
            hw = (self.geometry.height, self.geometry.width)
            if scene_encoder == "dcgan":
                self.scene_net = DCGANEncoder(raster_channels, scene_base_channels, scene_num_blocks, norm)
            else:
                self.scene_net = TimmEncoder(
                    scene_encoder, raster_channels, norm="layer", timm_kwargs=scene_backbone_kwargs, double_backward=True
                )
            scene_dim = self.scene_net.out_features
            map_size = self.scene_net.feature_map_size(hw)
            if scene_head == "full":
                self.scene_head = nn.Sequential(FullMapHead(scene_dim, map_size, scene_dim), nn.LeakyReLU(0.2))
            embed += scene_dim
        self.head = mlp(embed, head_hidden, 1)

    def scene_receptive_field(self) -> tuple[int, int] | None:
        """Receptive field ``(rows, cols)`` in raster pixels of the scene vector (None without a scene)."""
        if self.scene_net is None:
            return None
        return receptive_field(*[m for m in (self.scene_net, self.scene_head) if m is not None])

    def scene_features(self, raster: torch.Tensor) -> torch.Tensor:
        """``raster [B, C, H, W]`` -> the scene vector ``[B, scene_dim]``."""
        if self.scene_head is None:
            return self.scene_net(raster)
        return self.scene_head(self.scene_net.forward_features(raster))

    def _past(self, batch: Batch, dtype: torch.dtype) -> torch.Tensor:
        """The LSTM sequence's past part ``[B, S, state_dim + 2]``: scaled states (invalid zeroed), valid, 0."""
        history, valid = batch.require("history", "history_valid", by=type(self).__name__)
        hist, hvalid = scale_states(history.to(dtype)), valid.to(dtype)
        return torch.cat((hist * hvalid[..., None], hvalid[..., None], torch.zeros_like(hvalid)[..., None]), dim=-1)

    def _future(self, traj: torch.Tensor) -> torch.Tensor:
        """The LSTM sequence's future part ``[..., T, state_dim + 2]``: scaled x, y, zero states, 1, 1."""
        fut_state = torch.cat((traj / POSITION_SCALE, traj.new_zeros(*traj.shape[:-1], self.state_dim - 2)), dim=-1)
        return torch.cat((fut_state, traj.new_ones(*traj.shape[:-1], 2)), dim=-1)

    def _sequence(self, batch: Batch, traj: torch.Tensor) -> torch.Tensor:
        """Past + future as one sequence ``[B, S + T, state_dim + 2]`` for the LSTM."""
        return torch.cat((self._past(batch, traj.dtype), self._future(traj)), dim=1)

    def forward(self, batch: Batch, traj: torch.Tensor) -> torch.Tensor:
        """Scores ``[B]`` of trajectories ``traj [B, T, 2]`` (actor frame, metres) given ``batch``.

        Reads ``batch.history``, ``batch.history_valid`` and, with a scene CNN, ``batch.raster``."""
        _check_traj(type(self).__name__, traj, batch, self.future_steps)
        return self.score(self.condition(batch), traj)

    def condition(self, batch: Batch) -> dict[str, torch.Tensor]:
        """The batch's part of the score, independent of the trajectory (`score` takes it; `critic_scorer`):
        ``{"past": [B, S * D + S] (mlp) or [B, S, D + 2] (lstm), "scene": [B, scene_dim] (use_scene)}``, so the
        scene CNN runs once per batch however many trajectory sets are scored."""
        dtype = self.head[0].weight.dtype
        if self.trajectory_encoder == "mlp":
            past = history_features(*batch.require("history", "history_valid", by=type(self).__name__)).to(dtype)
        else:
            past = self._past(batch, dtype)
        if self.scene_net is None:
            return {"past": past}
        hw = (self.geometry.height, self.geometry.width) if self.scene_head is not None else None  # pooling: any size
        raster = _scene_raster(type(self).__name__, batch, self.raster_channels, hw)
        return {"past": past, "scene": self.scene_features(raster.to(dtype))}

    def score(self, cond: dict[str, torch.Tensor], traj: torch.Tensor) -> torch.Tensor:
        """Scores ``[..., B]`` of ``traj [..., B, T, 2]`` against a batch's `condition` (each set of ``B``
        trajectories gets ``forward``'s scores)."""
        past = cond["past"]
        B = past.shape[0]
        _check_scored(type(self).__name__, traj, B, self.future_steps)
        lead = traj.shape[:-3]
        if self.trajectory_encoder == "mlp":
            feats = self.encoder(torch.cat((past.expand(*lead, -1, -1), traj.flatten(-2) / POSITION_SCALE), dim=-1))
        else:
            seq = torch.cat((past.expand(*lead, *past.shape), self._future(traj)), dim=-2)
            _, (feats, _) = self.encoder(seq.flatten(0, -3))
            feats = feats.view(*lead, B, -1)
        if "scene" in cond:
            feats = torch.cat((feats, cond["scene"].expand(*lead, -1, -1)), dim=-1)
        return self.head(feats).squeeze(-1)
