"""Social-LSTM (Alahi et al., CVPR 2016) for the zoo's batches: the ``social_lstm`` zoo entry.

`SocialLSTM` — per-agent LSTM (shared weights), social pooling grid of ``grid_size x grid_size`` cells
spanning ``neighborhood_size`` metres around each agent; neighbours' previous hidden states are summed per
cell (paper eq. 1), the social tensor and the input are embedded with ReLU and concatenated as the LSTM
input (eq. 2-3), the hidden state gives a bivariate Gaussian (mu, sigma = exp, rho = tanh) over the next
displacement (eq. 4-5). Training minimises its NLL (`SocialLSTM.nll`) with teacher forcing of the target;
neighbours are rolled out with their predicted means. Only the future displacements are scored (the
original also scores the observed steps, which here may be steps of another size). Sampling draws from the
Gaussians of every agent at every step. The target and its neighbours are agents of one joint roll-out
(`scgan_zoo.models.social_agents`); every time step comes from the model's `TimeLayout`: the history is
encoded at ``history_dt``, the future decoded at ``future_dt``. The occupancy grid is axis-aligned with the
target's actor frame (the original aligns it with the world/image axes) and measured in metres. Cost: the
social tensor is ``[B*K, 1+N, grid_size**2, hidden_dim]`` per step (about 0.7 GB at B = 64, K = 20, N = 16
with the defaults), which `embedded_social_tensor` never builds.

==========================  ========  =====================================================================
Social-LSTM value           default   source
==========================  ========  =====================================================================
embedding_dim               64        paper Sec. 4 ("embedding dimension for the spatial coordinates is 64")
hidden_dim                  128       paper Sec. 4 (fixed hidden state dimension of 128)
grid_size                   8         paper Sec. 4 (8 x 8 pooling grid, no overlap)
neighborhood_size           32.0 m    zoo choice: the paper's N_o = 32 is in pedestrian-video units; 32 m
                                      over 8 cells gives 4 m cells (about one car length)
ReLU on both embeddings     yes       paper Sec. 3.1 (phi = embedding with ReLU)
optimizer                   RMSprop   paper Sec. 4 (RMSprop, learning rate 0.003): `tasks.social_lstm`
gradient clipping           10        public PyTorch code (quancore/social-lstm ``--grad_clip 10``), a
                                      Trainer setting (``gradient_clip_val``)
==========================  ========  =====================================================================
"""

from __future__ import annotations

from typing import Any, Literal

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from scgan_zoo.batch import Batch
from scgan_zoo.checks import check_positive
from scgan_zoo.models.layers import masked_lstm_step
from scgan_zoo.models.registry import register_model
from scgan_zoo.models.social_agents import (
    agent_tracks,
    group_members,
    history_times,
    masked_velocities,
    rotate,
    whole_window_index,
)
from scgan_zoo.schema import PAPER_LAYOUT, TimeLayout

_LOG_2PI = 1.8378770664093453


def _future(batch: Batch, steps: int) -> tuple[Tensor, Tensor]:
    fut, fut_valid = batch.require("future", "future_valid", by="the Social models' training loss")
    if fut.shape[1] != steps:
        raise ValueError(f"Batch.future must have the model's {steps} points, got {tuple(fut.shape)}")
    return fut, fut_valid



def social_grid_cells(rel: Tensor, neighborhood_size: float, grid_size: int) -> tuple[Tensor, Tensor]:
    """Social-LSTM grid cell of each relative position.

    ``rel [..., 2]`` = other minus own position (m, actor-frame axes). The grid is
    ``grid_size x grid_size`` square cells covering ``[-S/2, S/2)`` in x and y (``S =
    neighborhood_size``) centred on the agent. Returns ``cell [...]`` (long, ``ix * grid_size +
    iy`` with ``ix`` counted along +x, ``iy`` along +y, from the low corner) and ``inside [...]``
    (bool); ``cell`` is clamped into range where ``inside`` is False.
    """
    idx = torch.floor((rel + neighborhood_size / 2) * (grid_size / neighborhood_size)).long()
    inside = ((idx >= 0) & (idx < grid_size)).all(dim=-1)
    idx = idx.clamp(0, grid_size - 1)
    return idx[..., 0] * grid_size + idx[..., 1], inside


def social_tensor(pos: Tensor, hidden: Tensor, present: Tensor, neighborhood_size: float, grid_size: int) -> Tensor:
    """Social-LSTM's pooled hidden-state tensor (paper eq. 1), dense (the model embeds it with
    `embedded_social_tensor`, which this form checks).

    ``pos [B, A, 2]``, ``hidden [B, A, H]``, ``present [B, A]`` -> ``[B, A, grid_size**2, H]``:
    entry ``(i, c)`` is the sum of ``hidden[j]`` over present agents ``j != i`` whose position
    relative to a present agent ``i`` falls in cell ``c`` (`social_grid_cells`); zero for absent ``i``.
    """
    A = pos.shape[1]
    rel = pos[:, None, :, :] - pos[:, :, None, :]  # [B, i, j, 2] = p_j - p_i
    cell, inside = social_grid_cells(rel, neighborhood_size, grid_size)
    not_self = ~torch.eye(A, dtype=torch.bool, device=pos.device)
    mask = inside & present[:, :, None] & present[:, None, :] & not_self
    onehot = F.one_hot(cell, grid_size * grid_size).to(hidden.dtype) * mask[..., None].to(hidden.dtype)
    return torch.einsum("bijc,bjh->bich", onehot, hidden)


def cell_blocks(weight: Tensor) -> tuple[Tensor, ...]:
    """The ``[E, H]`` blocks of the social embedding's weight ``[E, cells, H]``, one per cell, by one unbind: its
    backward stacks the blocks' gradients once, where indexing a block per cell (``weight[:, c]``) made each
    backward fill a zero tensor of the whole weight (half of a training step on ETH/UCY batches)."""
    return weight.unbind(1)


def embedded_social_tensor(
    pos: Tensor, hidden: Tensor, present: Tensor, neighborhood_size: float, grid_size: int, embedding: nn.Linear
) -> Tensor:
    """``embedding(social_tensor(...).flatten(2))`` ``[B, A, E]``, computed from the occupied cells only.

    Equal to the dense form (up to the order of the sums) but without the ``[B, A, grid_size^2 H]`` tensor:
    the embedding is linear, ``b + sum_c W_c s_c`` over the cells ``c`` of the flattened tensor, so each
    occupied (agent, cell) entry ``s_c`` (the summed hidden states of the neighbours in it) is multiplied by
    its own ``E x H`` block ``W_c`` of the weight, one matrix product per occupied cell index. Rows without a
    neighbour in their grid get ``embedding``'s bias (the embedding of a zero tensor).
    """
    B, A, H = hidden.shape
    G2 = grid_size * grid_size
    E = embedding.out_features
    rel = pos[:, None, :, :] - pos[:, :, None, :]  # [B, i, j, 2] = p_j - p_i
    cell, inside = social_grid_cells(rel, neighborhood_size, grid_size)
    not_self = ~torch.eye(A, dtype=torch.bool, device=pos.device)
    b, i, j = (inside & present[:, :, None] & present[:, None, :] & not_self).nonzero(as_tuple=True)
    keys, entry_of_pair = torch.unique((b * A + i) * G2 + cell[b, i, j], return_inverse=True)  # occupied (row, cell)
    summed = hidden.new_zeros(keys.numel(), H).index_add(0, entry_of_pair, hidden[b, j])  # [U, H]
    rows, cells = keys // G2, keys % G2
    order = torch.argsort(cells, stable=True)  # entries grouped by cell index
    cell_ids, counts = torch.unique_consecutive(cells[order], return_counts=True)
    blocks = cell_blocks(embedding.weight.view(E, G2, H))
    parts = [summed[idx] @ blocks[c].T for c, idx in zip(cell_ids.tolist(), order.split(counts.tolist()), strict=True)]
    base = embedding.bias if embedding.bias is not None else hidden.new_zeros(E)
    out = base.expand(B * A, E)
    if parts:
        out = out.index_add(0, rows[order], torch.cat(parts))
    return out.reshape(B, A, E)


def bivariate_gaussian_nll(x: Tensor, mu: Tensor, sigma: Tensor, rho: Tensor) -> Tensor:
    """Negative log density of a 2-D Gaussian: ``x, mu, sigma [..., 2]``, ``rho [...]`` -> ``[...]``."""
    z = (x - mu) / sigma
    one_m_r2 = 1.0 - rho * rho
    quad = (z[..., 0] ** 2 + z[..., 1] ** 2 - 2.0 * rho * z[..., 0] * z[..., 1]) / one_m_r2
    return _LOG_2PI + torch.log(sigma).sum(-1) + 0.5 * torch.log(one_m_r2) + 0.5 * quad


def sample_bivariate_gaussian(mu: Tensor, sigma: Tensor, rho: Tensor) -> Tensor:
    """One draw per entry: ``mu, sigma [..., 2]``, ``rho [...]`` -> ``[..., 2]`` (Cholesky factor)."""
    eps = torch.randn_like(mu)
    x = mu[..., 0] + sigma[..., 0] * eps[..., 0]
    y = mu[..., 1] + sigma[..., 1] * (rho * eps[..., 0] + torch.sqrt(1.0 - rho * rho) * eps[..., 1])
    return torch.stack((x, y), dim=-1)


FRAMES = ("actor", "world")
"""`SocialLSTM`'s ``frame``: ``"actor"`` (inputs, grid and outputs on the axes of the target's actor frame) or
``"world"`` (on world axes, as the original's grid; the origin stays the target at t_c, and the returned futures
are rotated back into the actor frame)."""

TEACHER_FORCING = ("target", "window")
"""`SocialLSTM`'s ``teacher_forcing`` in training: ``"target"`` (each sample's target takes its ground truth and is
scored, its neighbours take their predicted means) or ``"window"`` (the original's training: on a batch of whole
windows, each window is rolled out once with every pedestrian taking its ground truth, and every pedestrian is
scored)."""


class SocialLSTM(nn.Module):
    """Social-LSTM: ``forward(batch, num_samples=K) -> [B, K, T, 2]`` samples, ``nll(batch)`` loss.

    Args:
        embedding_dim: size of the input (velocity) embedding and of the social-tensor embedding.
        hidden_dim: LSTM hidden size.
        grid_size: cells per side of the social pooling grid.
        neighborhood_size: side of the pooling grid (m), centred on each agent.
        time_layout: the data's `TimeLayout` (None: the paper's); the model predicts its future points.
        frame: `FRAMES`: ``"actor"`` (default) or ``"world"`` (world axes, as the original; needs ``meta``'s actor
            frames).
        teacher_forcing: `TEACHER_FORCING`: ``"target"`` (default) or ``"window"`` (every pedestrian of a window
            teacher-forced and scored in one roll-out; needs ``frame="world"`` and training batches of whole
            windows, ``data.batch_by: window``). Evaluation's ``nll`` is the target's either way.
    """

    def __init__(
        self,
        embedding_dim: int = 64,
        hidden_dim: int = 128,
        grid_size: int = 8,
        neighborhood_size: float = 32.0,
        time_layout: TimeLayout | None = None,
        frame: Literal["actor", "world"] = "actor",
        teacher_forcing: Literal["target", "window"] = "target",
    ) -> None:
        super().__init__()
        self.time_layout = time_layout or PAPER_LAYOUT
        future_steps, history_dt, future_dt = (
            self.time_layout.future_steps, self.time_layout.history_dt, self.time_layout.future_dt
        )
        check_positive(
            "SocialLSTM", embedding_dim=embedding_dim, hidden_dim=hidden_dim, grid_size=grid_size,
            neighborhood_size=neighborhood_size, future_steps=future_steps, history_dt=history_dt,
            future_dt=future_dt,
        )
        if frame not in FRAMES:
            raise ValueError(f"SocialLSTM: frame must be one of {FRAMES}, got {frame!r}")
        if teacher_forcing not in TEACHER_FORCING:
            raise ValueError(f"SocialLSTM: teacher_forcing must be one of {TEACHER_FORCING}, got {teacher_forcing!r}")
        if teacher_forcing == "window" and frame != "world":
            raise ValueError("SocialLSTM: teacher_forcing='window' rolls a window's pedestrians out together, on one "
                             "set of axes: it needs frame='world'")
        self.embedding_dim = embedding_dim
        self.hidden_dim = hidden_dim
        self.grid_size = grid_size
        self.neighborhood_size = float(neighborhood_size)
        self.future_steps = future_steps
        self.history_dt = float(history_dt)
        self.future_dt = float(future_dt)
        self.frame, self.teacher_forcing = frame, teacher_forcing
        self.input_embedding = nn.Linear(2, embedding_dim)
        self.tensor_embedding = nn.Linear(grid_size * grid_size * hidden_dim, embedding_dim)
        self.cell = nn.LSTMCell(2 * embedding_dim, hidden_dim)
        self.output = nn.Linear(hidden_dim, 5)  # mu_x, mu_y, log sigma_x, log sigma_y, atanh rho

    def _step(self, vel: Tensor, pos: Tensor, present: Tensor, update: Tensor, h: Tensor, c: Tensor):
        """LSTM step of all agents ``[B, A, ...]``: input velocity, pooling at ``pos`` over ``h_{t-1}``."""
        pooled = embedded_social_tensor(pos, h, present, self.neighborhood_size, self.grid_size, self.tensor_embedding)
        x = torch.cat((F.relu(self.input_embedding(vel)), F.relu(pooled)), dim=-1)
        return masked_lstm_step(self.cell, x, h, c, update)

    def _gaussian(self, h: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        out = self.output(h)
        rho = torch.tanh(out[..., 4]) * (1.0 - 1e-4)  # keep 1 - rho^2 away from 0
        return out[..., :2], torch.exp(out[..., 2:4]), rho

    def _heading(self, batch: Batch) -> Tensor | None:
        """The targets' world headings ``[B]`` (rad) with ``frame="world"``, else None."""
        if self.frame == "actor":
            return None
        return batch.actor_frames(by="SocialLSTM(frame='world')")[1]

    def _encode(self, pos: Tensor, valid: Tensor) -> tuple[Tensor, Tensor]:
        """Run the history ``pos [B, A, S, 2]`` (m, zero where not ``valid [B, A, S]``): ``(h, c)`` ``[B, A, H]``."""
        B, A, S, _ = pos.shape
        vel, defined = masked_velocities(pos, valid, history_times(S, self.history_dt))
        h = pos.new_zeros(B, A, self.hidden_dim)
        c = torch.zeros_like(h)
        for t in range(1, S):
            h, c = self._step(vel[:, :, t - 1], pos[:, :, t], valid[:, :, t], defined[:, :, t - 1], h, c)
        return h, c

    def _decode(self, h: Tensor, c: Tensor, q: Tensor, active: Tensor, mode: str, fut: Tensor | None = None,
                teach: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """Decode ``future_steps`` points for every ``active [B, A]`` agent from its state ``(h, c)`` and t_c
        position ``q [B, A, 2]``.

        ``mode``: ``"sample"`` (draw every agent's displacement) or ``"mean"`` (every agent takes its mean); with
        ``fut [B, A, T, 2]`` and ``teach [B, A, T]`` (teacher forcing), an agent takes its ground truth where
        ``teach`` is set. Returns agent 0's positions ``[B, T, 2]`` and the per-step NLL of the ground truth
        ``[B, A, T]`` (empty without ``fut``; only meaningful where ``teach``)."""
        targets, nlls = [], []
        for k in range(self.future_steps):
            mu, sigma, rho = self._gaussian(h)
            disp = sample_bivariate_gaussian(mu, sigma, rho) if mode == "sample" else mu
            if fut is not None and teach is not None:
                gt = fut[:, :, k] - q
                nlls.append(bivariate_gaussian_nll(gt, mu, sigma, rho))
                disp = torch.where(teach[:, :, k, None], gt, disp)
            q = q + disp * active[..., None].to(disp.dtype)
            targets.append(q[:, 0])
            if k + 1 < self.future_steps:
                h, c = self._step(disp / self.future_dt, q, active, active, h, c)
        nll = torch.stack(nlls, dim=2) if nlls else q.new_zeros(0)
        return torch.stack(targets, dim=1), nll

    def _rollout(self, batch: Batch, num_samples: int, mode: str) -> tuple[Tensor, Tensor]:
        """Each sample's agents rolled out (`_decode`): the target's positions ``[B, K, T, 2]`` (actor frame) and,
        for ``mode="teacher"`` (``num_samples`` 1: the target takes its ground truth where ``future_valid``, the
        neighbours their means), the target's per-step NLL ``[B, T]`` (else empty)."""
        pos, valid = agent_tracks(batch)
        heading = self._heading(batch)
        if heading is not None:
            pos = rotate(pos, heading.to(pos))
        h, c = self._encode(pos, valid)
        active = valid[:, :, -1].clone()
        active[:, 0] = True  # the target's t_c position is the frame origin by construction
        B, A = active.shape
        K = num_samples
        q = pos[:, :, -1]
        h, c, q, active = (x.repeat_interleave(K, dim=0) for x in (h, c, q, active))  # [B*K, A, ...]
        fut = teach = None
        if mode == "teacher":
            gt, gt_valid = _future(batch, self.future_steps)
            if heading is not None:
                gt = rotate(gt, heading.to(gt))
            fut = torch.zeros(B, A, self.future_steps, 2, dtype=q.dtype, device=q.device)
            fut[:, 0] = gt
            teach = torch.zeros(B, A, self.future_steps, dtype=torch.bool, device=q.device)
            teach[:, 0] = gt_valid
        traj, nll = self._decode(h, c, q, active, "sample" if mode == "sample" else "mean", fut, teach)
        if heading is not None:  # world axes -> each target's actor frame
            traj = rotate(traj, -heading.to(traj).repeat_interleave(K))
        return traj.view(B, K, self.future_steps, 2), nll[:, 0] if mode == "teacher" else nll

    def _window_nll(self, batch: Batch, windows: Tensor) -> Tensor:
        """`nll` with ``teacher_forcing="window"`` on a batch of whole windows (`whole_window_index`): each window's
        pedestrians (its samples' targets, world axes, the window's first sample at the origin) rolled out once,
        every one taking its ground truth; the mean NLL over every pedestrian's valid future steps."""
        fut, fut_valid = _future(batch, self.future_steps)
        origin, heading = batch.actor_frames(by="SocialLSTM(teacher_forcing='window')")
        hist = batch.history[..., :2]
        origin, heading = origin.to(hist), heading.to(hist)
        W = int(windows.max()) + 1
        row = torch.empty(W, dtype=torch.long, device=windows.device).scatter_(
            0, windows, torch.arange(len(batch), device=windows.device))  # a sample of each window
        members = group_members(windows)[row]  # [W, width]: each window's samples, then -1
        present = members >= 0
        idx = members.clamp_min(0)
        shift = (origin[idx] - origin[idx[:, :1]])[:, :, None]  # [W, width, 1, 2]: to the window's first sample
        h_valid = batch.history_valid[idx] & present[..., None]
        f_valid = fut_valid[idx] & present[..., None]
        pos = torch.where(h_valid[..., None], rotate(hist[idx], heading[idx]) + shift, torch.zeros_like(shift))
        gt = rotate(fut[idx].to(hist), heading[idx]) + shift
        h, c = self._encode(pos, h_valid)
        _, nll = self._decode(h, c, pos[:, :, -1], present, "mean", gt, f_valid)
        weight = f_valid.to(nll.dtype)
        return (nll * weight).sum() / weight.sum().clamp_min(1.0)

    def forward(self, batch: Batch, num_samples: int = 1, mean: bool = False) -> Tensor:
        """``num_samples`` sampled futures ``[B, K, T, 2]`` (actor frame, m); ``mean=True`` (K = 1)
        rolls every agent out with its predicted means instead. Reads ``batch.history``,
        ``batch.neighbors`` and their flags (and ``meta``'s actor frames with ``frame="world"``)."""
        if num_samples < 1:
            raise ValueError(f"SocialLSTM: num_samples must be >= 1, got {num_samples}")
        if mean and num_samples != 1:
            raise ValueError(f"SocialLSTM: mean=True gives one trajectory; got num_samples={num_samples}")
        return self._rollout(batch, num_samples, "mean" if mean else "sample")[0]

    def nll(self, batch: Batch) -> Tensor:
        """Mean bivariate Gaussian NLL of the ground-truth 0.5 s displacements over the valid future steps
        (teacher forcing; each displacement is from the previous — true or, where invalid, predicted-mean —
        position): in training with ``teacher_forcing="window"``, of every pedestrian of each window (`_window_nll`);
        else (and in evaluation, so that ``val/nll`` means one thing) of the targets, their neighbours rolled out
        on their means."""
        if self.teacher_forcing == "window" and self.training:
            windows = whole_window_index(batch)
            if windows is not None:
                return self._window_nll(batch, windows)
            raise ValueError("SocialLSTM(teacher_forcing='window') trains on batches of whole windows "
                                 "(`data.batch_by: window` on windowed data such as `data ethucy`); this training "
                                 "batch is not one (a window split, a neighbour missing, or no meta['window'])")
        _, nll = self._rollout(batch, 1, "teacher")
        valid = _future(batch, self.future_steps)[1].to(nll.dtype)
        return (nll * valid).sum() / valid.sum().clamp_min(1.0)



@register_model(tiny={"embedding_dim": 8, "hidden_dim": 12, "grid_size": 4, "neighborhood_size": 16.0})
def social_lstm(**kwargs: Any) -> SocialLSTM:
    """Social-LSTM (Alahi et al. 2016): social pooling grid, bivariate Gaussian maximum likelihood."""
    return SocialLSTM(**kwargs)
