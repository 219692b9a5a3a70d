"""The Social models' view of a batch (`scgan_zoo.models.social_lstm`, `scgan_zoo.models.social_gan`).

Both originals are pedestrian models over world-frame scenes sampled at 2.5 Hz (0.4 s steps, 8
observed + 8/12 predicted). Here every sample is one target with its ``N`` nearest neighbours, all in
the target's actor frame at t_c (`scgan_zoo.schema`), at the data's `TimeLayout` (the paper's: a 10 Hz
history of 5 states, 0.4 s, and a 2 Hz future of 8 points, 0.5 s .. 4 s). The adaptation both share:

* **Agents.** Agent 0 is the target, agents 1..N the neighbour rows (`agent_tracks`); an agent takes
  part at a step only where its ``*_valid`` flag is set (padding rows never do, and are zeroed before
  use, so their content cannot leak). The target is always rolled out; a neighbour is rolled out when
  it is observed at t_c (its future start point is known).
* **Two step sizes, one recurrent model.** All LSTM inputs are finite-difference *velocities*
  (displacement / elapsed time, m/s, from the last valid point: `masked_velocities`), so history steps
  ``history_dt`` apart and future steps ``future_dt`` apart share one input embedding; this is the
  originals' relative-displacement input ("rel" in sgan) divided by the step length. Outputs are
  displacements in metres per future step.
* **Joint roll-out.** Neighbours' futures are unknown, so wherever the interaction is re-pooled
  during decoding (Social-LSTM always; Social-GAN with ``pool_every_timestep=True``) the target and
  its neighbours are decoded together by the shared LSTM and pooled over their *predicted*
  positions at every step, as both originals do at test time; only the target is returned/scored.
  Rows that are not updated at a step keep their state (`scgan_zoo.models.layers.masked_lstm_step`).
"""

from __future__ import annotations

import torch
from torch import Tensor

from scgan_zoo.batch import Batch


def agent_tracks(batch: Batch) -> tuple[Tensor, Tensor]:
    """Target + neighbour history positions ``[B, 1+N, S, 2]`` and flags ``[B, 1+N, S]``.

    Agent 0 is the target (``history``/``history_valid``), agents 1..N the ``neighbors`` rows that are
    observed somewhere in the batch (N <= the batch's neighbour rows). Invalid entries are zeroed so
    padding content never reaches the models.
    """
    hist, hist_valid, nbrs, nbrs_valid = batch.require(
        "history", "history_valid", "neighbors", "neighbors_valid", by="the Social models"
    )
    # Neighbour rows unobserved in the whole batch (padding) are dropped: they reach no agent (pooling is
    # over present agents), and the models' pairwise terms grow with the square of the agent count.
    observed = nbrs_valid.any(dim=2).any(dim=0)
    if not bool(observed.all()):
        keep = observed.nonzero().squeeze(1)
        nbrs, nbrs_valid = nbrs.index_select(1, keep), nbrs_valid.index_select(1, keep)
    pos = torch.cat((hist[:, None, :, :2], nbrs[..., :2]), dim=1)
    valid = torch.cat((hist_valid[:, None], nbrs_valid), dim=1)
    return torch.where(valid[..., None], pos, torch.zeros_like(pos)), valid


def history_times(steps: int, dt: float) -> Tensor:
    """Times (s) of ``steps`` history rows ``dt`` s apart, oldest first, the last one 0: ``[steps]``."""
    return (torch.arange(steps, dtype=torch.float32) - (steps - 1)) * dt


def masked_velocities(pos: Tensor, valid: Tensor, times: Tensor) -> tuple[Tensor, Tensor]:
    """Finite-difference velocities from the last valid point.

    ``pos [..., L, 2]``, ``valid [..., L]``, ``times [L]`` (s, increasing) -> ``vel [..., L-1, 2]``
    and ``defined [..., L-1]``: step ``t`` (row ``t+1``) has velocity ``(p_{t+1} - p_last) /
    (time_{t+1} - time_last)`` where ``p_last`` is the latest valid earlier row; it is defined when
    row ``t+1`` and some earlier row are valid (else the velocity is 0).
    """
    times = times.to(pos)
    last_pos = pos[..., 0, :]
    last_time = times[0].expand(valid.shape[:-1])
    seen = valid[..., 0]
    vels, defined = [], []
    for t in range(1, pos.shape[-2]):
        ok = valid[..., t] & seen
        dt = (times[t] - last_time).clamp_min(1e-6)
        v = (pos[..., t, :] - last_pos) / dt[..., None]
        vels.append(torch.where(ok[..., None], v, torch.zeros_like(v)))
        defined.append(ok)
        now = valid[..., t]
        last_pos = torch.where(now[..., None], pos[..., t, :], last_pos)
        last_time = torch.where(now, times[t].expand_as(last_time), last_time)
        seen = seen | now
    return torch.stack(vels, dim=-2), torch.stack(defined, dim=-1)




INPUT_FRAMES = ("actor", "sgan")
"""The Social-GAN networks' input frames (their ``input_frame`` argument): ``"actor"`` (the zoo's: positions in
the target's actor frame, LSTM inputs velocities in m/s) or ``"sgan"`` (as sgan's code: world axes, i.e. no
rotation into the target's heading, the origin still the target at t_c; LSTM inputs the displacements of each
step in metres, the first observed step's being 0; `sgan_frame_inputs`)."""


def check_input_frame(owner: str, input_frame: str) -> None:
    if input_frame not in INPUT_FRAMES:
        raise ValueError(f"{owner}: input_frame must be one of {INPUT_FRAMES}, got {input_frame!r}")


def rotate(xy: Tensor, angle: Tensor) -> Tensor:
    """``xy [*L, ..., 2]`` rotated counter-clockwise by ``angle [*L]`` (rad, one per leading index, e.g. ``[B]``)
    about the origin."""
    shape = tuple(angle.shape) + (1,) * (xy.dim() - 1 - angle.dim())
    c, s = torch.cos(angle).view(shape).to(xy), torch.sin(angle).view(shape).to(xy)
    x, y = xy[..., 0], xy[..., 1]
    return torch.stack((c * x - s * y, s * x + c * y), dim=-1)


def sgan_frame_inputs(pos: Tensor, valid: Tensor, times: Tensor, heading: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """sgan's inputs from actor-frame tracks: ``pos [B, A, L, 2]`` (m), ``valid [B, A, L]``, ``times [L]`` (s),
    the targets' world headings ``heading [B]`` (rad, `Batch.actor_frames`).

    Returns ``world_pos [B, A, L, 2]`` (the positions on world axes: rotated by ``heading``, origin kept),
    ``steps [B, A, L, 2]`` (m: ``steps[..., 0, :] = 0`` as sgan's ``obs_traj_rel`` starts; ``steps[..., t, :]`` the
    displacement from row ``t-1``, from the last valid row scaled to one step ``times[t] - times[t-1]`` where
    rows are missing) and ``defined [B, A, L]`` (row 0: valid; later rows as `masked_velocities`)."""
    world = rotate(pos, heading)
    vel, defined = masked_velocities(world, valid, times)
    dt = torch.diff(times.to(vel)).view(*([1] * (vel.dim() - 2)), -1, 1)
    steps = torch.cat((torch.zeros_like(world[..., :1, :]), vel * dt), dim=-2)
    return world, steps, torch.cat((valid[..., :1], defined), dim=-1)


def group_members(groups: Tensor) -> Tensor:
    """``[N, width]`` long: for each row of ``groups [N]`` (int ids), the rows of its group in order, then -1
    (``width`` = the largest group)."""
    N = groups.shape[0]
    _, group = torch.unique(groups, return_inverse=True)
    order = torch.argsort(group, stable=True)
    sizes = torch.bincount(group)
    starts = torch.cumsum(sizes, 0) - sizes
    slot = torch.arange(int(sizes.max()), device=groups.device)
    members = torch.where(slot[None, :] < sizes[:, None], order[(starts[:, None] + slot[None, :]).clamp_max(N - 1)], -1)
    return members[group]


def whole_window_index(batch: Batch) -> Tensor | None:
    """``[B]`` window indices (`Batch.window_index`) when the batch holds whole windows of `scgan_zoo.data.windows`
    samples, i.e. every sample's agents are exactly its window's other samples in the batch (``data.batch_by:
    window``); else None (also without ``meta``'s window and actor frames).

    Checked, not assumed: histories fully observed; each sample's observed neighbour rows fully observed, as many
    as the other samples of its window, each at one of those samples' t_c position in the world (within 1 mm,
    `Batch.actor_frames`)."""
    if not batch.meta or any("window" not in m or "origin_world" not in m or "heading_world" not in m
                             for m in batch.meta):
        return None
    nbrs, nbrs_valid = batch.neighbors, batch.neighbors_valid
    if nbrs is None or nbrs_valid is None or batch.history_valid is None:
        return None
    observed = nbrs_valid.any(dim=2)  # [B, N]
    if not bool(batch.history_valid.all()) or not bool((nbrs_valid == observed[..., None]).all()):
        return None
    windows = batch.window_index(by="whole_window_index")
    sizes = torch.bincount(windows)
    if not bool((observed.sum(1) == sizes[windows] - 1).all()):
        return None
    origin, heading = batch.actor_frames(by="whole_window_index")
    b, k = observed.nonzero(as_tuple=True)  # the observed neighbour rows
    at_tc = origin[b] + rotate(nbrs[b, k, -1, :2].to(origin), heading[b])  # [M, 2] world
    cand = group_members(windows)[b]  # [M, width]: the samples of each row's window
    # squared differences written out (cdist's matrix-product form loses millimetres at world coordinates of
    # tens of metres; vector_norm over a last dimension of 2 is slow)
    d = at_tc[:, None, :] - origin[cand.clamp_min(0)]
    sq = (d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]).masked_fill(cand < 0, float("inf"))
    return windows if bool((sq.amin(dim=1) < 1e-6).all()) else None
