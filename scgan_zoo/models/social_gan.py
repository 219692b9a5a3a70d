"""Social-GAN (Gupta et al., CVPR 2018) for the zoo's batches: the ``social_gan`` and ``social_gan_20vp20``
zoo entries and the latter's pretrained ETH/UCY checkpoints.

Social-GAN (`SocialGAN`: `SocialGANGenerator` + `SocialGANCritic`) — LSTM encoder over each agent's
history; the pooling module (`PoolHiddenNet`: for every pair, the embedded relative position
``p_j - p_i`` at t_c concatenated with ``h_j``, an MLP, max over j, the agent itself included as in
sgan); an MLP maps [encoder state, pooled vector] to the decoder's initial hidden state minus
``noise_dim`` entries, which are filled with Gaussian noise shared by all agents of a sample
("global" noise mixing); the LSTM decoder predicts displacements (``hidden2pos``) fed back through
the input embedding. The target and its neighbours are agents as `scgan_zoo.models.social_agents`
describes; every time step comes from the model's `TimeLayout`. With the default pool-once decoder the
neighbours cannot influence the target after the encoder, so only the target is decoded (identical
output, N+1 times cheaper). The critic (sgan's ``d_type='local'``, the paper's) encodes the target's past
+ future velocities with an LSTM and scores the last hidden state with an MLP (sgan's released
SGAN-20VP-20 models use ``d_type='global'``, which pools over the other agents' futures: unknown
here, so not offered). The variety ("best of k") loss lives in the GAN training task
(``variety_loss_weight``), not here.

==========================  ========  =====================================================================
Social-GAN value            default   source
==========================  ========  =====================================================================
embedding_dim               16        sgan ``scripts/run_traj.sh`` (``--embedding_dim 16``), paper Sec. 4
encoder_hidden_dim          32        sgan ``run_traj.sh`` (``--encoder_h_dim_g 32``; paper Sec. 4 states 16)
decoder_hidden_dim          32        sgan ``run_traj.sh`` (``--decoder_h_dim 32``), paper Sec. 4
mlp_dim                     64        sgan ``run_traj.sh`` (``--mlp_dim 64``)
bottleneck_dim              32        sgan ``run_traj.sh`` (``--bottleneck_dim 32``)
pool_mlp_dim                512       sgan ``models.py`` (PoolHiddenNet's hidden layer, fixed there)
noise_dim                   8         sgan ``run_traj.sh`` (``--noise_dim 8``, gaussian, ``global`` mix)
pool_every_timestep         False     sgan ``run_traj.sh`` (``--pool_every_timestep 0``), TRAINING.md
critic_hidden_dim           64        sgan ``train.py`` / ``run_traj.sh`` (``--encoder_h_dim_d 64``)
critic_mlp_dim              64        sgan ``run_traj.sh`` (``--mlp_dim 64``, shared by all MLPs)
batch norm / dropout        off / 0   sgan ``train.py`` / ``run_traj.sh`` (``--batch_norm 0 --dropout 0``)
Linear init                 kaiming   sgan ``train.py`` (``init_weights``: kaiming_normal on Linear weights)
original optimizer          Adam 1e-3 sgan ``run_traj.sh`` (g/d learning rate 1e-3), paper Sec. 4; the zoo's
                                      `TrajectoryGAN` uses its WGAN-GP Adam for every GAN
variety loss weight / k     1 / 20    sgan ``run_traj.sh`` (``--l2_loss_weight 1``; ``--best_k 10`` there, 20
                                      in the paper's SGAN-20VP-20): task ``variety_loss_weight`` /
                                      ``variety_samples``
variety loss form           sgan's    sgan ``train.py`` (squared error of the step displacements, best of k,
                                      summed over the batch): task ``variety_loss_form: sgan`` in the
                                      SGAN-20VP-20 config; the zoo's default ``ade`` (mean best-of-k ADE)
                                      weighs ~64x less against the adversarial loss
generator grad clip         1.5       sgan ``run_traj.sh`` (``--clipping_threshold_g 1.5``); not applied: the
                                      zoo's GAN task has no clipping option
==========================  ========  =====================================================================

Deviations from sgan, on purpose: the zoo trains every GAN with WGAN-GP (n_critic 3 : 1) for a
fair comparison, whereas Social-GAN used the standard (BCE) GAN loss with 2 : 1 steps; so the
critic's final layer is linear (sgan's ``make_mlp`` puts a ReLU after the last layer too, which
would clamp a Wasserstein critic's scores at 0) and its LSTM is written with plain tensor ops
(`plain_lstm_cell`), because cuDNN's LSTM has no double backward and CUDA's ``nn.LSTMCell`` uses a
fused kernel, while the gradient penalty needs d/d(params) of d(score)/d(traj) on every device.
Only the critic needs this; the generators use ``nn.LSTMCell``.
"""

from __future__ import annotations

from typing import Any, Literal

import torch
from torch import Tensor, nn

from scgan_zoo.batch import Batch
from scgan_zoo.checks import check_positive
from scgan_zoo.models.gan import GANModel
from scgan_zoo.models.layers import masked_lstm_step, mlp, plain_lstm_cell
from scgan_zoo.models.registry import PretrainedCfg, register_model, register_pretrained
from scgan_zoo.models.social_agents import (
    agent_tracks,
    check_input_frame,
    group_members,
    history_times,
    masked_velocities,
    rotate,
    sgan_frame_inputs,
    whole_window_index,
)
from scgan_zoo.schema import PAPER_LAYOUT, TimeLayout


def _kaiming_linear(module: nn.Module) -> None:
    if isinstance(module, nn.Linear):
        nn.init.kaiming_normal_(module.weight)



class PoolHiddenNet(nn.Module):
    """Social-GAN's pooling module: ``(hidden [B, A, H], pos [B, A, 2], present [B, A]) -> [B, Q, D]``.

    For agent ``i``: ``max_j MLP([embed(p_j - p_i), h_j])`` over present agents ``j`` (``i`` included,
    as in sgan); zero rows for absent ``i``. MLP ``[embedding + H, mlp_dim, bottleneck_dim]``, ReLU
    after each layer. ``queries`` (default all ``A``) pools for the first ``Q`` agents only: the pairs,
    and so the cost, are ``B Q A`` instead of ``B A^2`` when only the target's vector is needed.
    """

    def __init__(self, embedding_dim: int, hidden_dim: int, mlp_dim: int, bottleneck_dim: int) -> None:
        super().__init__()
        self.spatial_embedding = nn.Linear(2, embedding_dim)
        self.mlp = mlp(embedding_dim + hidden_dim, [mlp_dim], bottleneck_dim, activation="relu", final_activation=True)

    def forward(self, hidden: Tensor, pos: Tensor, present: Tensor, queries: int | None = None) -> Tensor:
        B, A, H = hidden.shape
        Q = A if queries is None else queries
        if not 1 <= Q <= A:
            raise ValueError(f"PoolHiddenNet: queries must be in [1, {A}] (the agents), got {queries}")
        rel = pos[:, None, :, :] - pos[:, :Q, None, :]  # [B, i < Q, j, 2] = p_j - p_i
        x = torch.cat((self.spatial_embedding(rel), hidden[:, None].expand(B, Q, A, H)), dim=-1)
        y = self.mlp(x).masked_fill(~present[:, None, :, None], torch.finfo(hidden.dtype).min)
        return y.amax(dim=2) * present[:, :Q, None].to(y.dtype)

    def pool_groups(self, hidden: Tensor, pos: Tensor, groups: Tensor, angle: Tensor | None = None) -> Tensor:
        """The pooling among the rows of each group: ``(hidden [N, H], pos [N, 2], groups [N] int) -> [N, D]``,
        row ``i`` pooling over the rows ``j`` of its group (itself included) as `forward` does over a sample's
        agents. ``angle [N]`` (rad): each query's ``p_j - p_i`` is rotated by ``-angle_i`` first (into its own
        frame). The MLP runs on the ``sum_g n_g^2`` pairs only (no padding pairs); twice differentiable."""
        N = hidden.shape[0]
        cand = group_members(groups)  # [N, width]
        width = cand.shape[1]
        mask = cand >= 0
        qi, si = mask.nonzero(as_tuple=True)
        j = cand[qi, si]
        rel = pos[j] - pos[qi]
        if angle is not None:
            rel = rotate(rel, -angle[qi])
        y = self.mlp(torch.cat((self.spatial_embedding(rel), hidden[j]), dim=-1))
        out = y.new_full((N, width, y.shape[-1]), torch.finfo(y.dtype).min).index_put((qi, si), y)
        return out.amax(dim=1)


class SocialGANGenerator(nn.Module):
    """Social-GAN generator: ``forward(batch, num_samples=K, noise=None) -> [B, K, T, 2]``.

    Args:
        embedding_dim: input (velocity) and relative-position embedding size.
        encoder_hidden_dim, decoder_hidden_dim: LSTM sizes.
        mlp_dim: hidden size of the context (and per-step pooling) MLPs.
        bottleneck_dim: pooled vector size.
        pool_mlp_dim: hidden size of the pooling module's MLP.
        noise_dim: Gaussian noise entries of the decoder's initial state (0 = deterministic).
        pool_every_timestep: also pool the decoder states at every future step (joint roll-out).
        time_layout: the data's `TimeLayout` (None: the paper's): the future points decoded, the seconds
            between history rows and between future points.
        noise_mix: where no noise is given, draw it per sample (``"sample"``, the default: one draw per target)
            or per window (``"window"``: one draw per ``Batch.meta["window"]`` and sample, shared by its
            pedestrians, sgan's ``noise_mix_type='global'`` with batches of whole windows).
        input_frame: ``"actor"`` (default) or ``"sgan"`` (`scgan_zoo.models.social_agents.INPUT_FRAMES`):
            with ``"sgan"`` the networks see world axes and step displacements, the futures are rotated back
            into the actor frame.
    """

    def __init__(
        self,
        embedding_dim: int = 16,
        encoder_hidden_dim: int = 32,
        decoder_hidden_dim: int = 32,
        mlp_dim: int = 64,
        bottleneck_dim: int = 32,
        pool_mlp_dim: int = 512,
        noise_dim: int = 8,
        pool_every_timestep: bool = False,
        time_layout: TimeLayout | None = None,
        noise_mix: Literal["sample", "window"] = "sample",
        input_frame: Literal["actor", "sgan"] = "actor",
    ) -> None:
        super().__init__()
        if noise_mix not in ("sample", "window"):
            raise ValueError(f"SocialGANGenerator: noise_mix must be 'sample' or 'window', got {noise_mix!r}")
        check_input_frame("SocialGANGenerator", input_frame)
        self.noise_mix, self.input_frame = noise_mix, input_frame
        check_positive(
            "SocialGANGenerator", embedding_dim=embedding_dim, encoder_hidden_dim=encoder_hidden_dim,
            decoder_hidden_dim=decoder_hidden_dim, mlp_dim=mlp_dim, bottleneck_dim=bottleneck_dim,
            pool_mlp_dim=pool_mlp_dim,
        )
        if not 0 <= noise_dim < decoder_hidden_dim:
            raise ValueError(
                f"SocialGANGenerator: noise_dim must be in [0, decoder_hidden_dim={decoder_hidden_dim}), got {noise_dim}"
            )
        self.noise_dim = noise_dim
        self.decoder_hidden_dim = decoder_hidden_dim
        self.pool_every_timestep = pool_every_timestep
        self.time_layout = time_layout or PAPER_LAYOUT
        self.future_steps = self.time_layout.future_steps
        self.history_dt = float(self.time_layout.history_dt)
        self.future_dt = float(self.time_layout.future_dt)
        self.encoder_embedding = nn.Linear(2, embedding_dim)
        self.encoder = nn.LSTMCell(embedding_dim, encoder_hidden_dim)
        self.pool_net = PoolHiddenNet(embedding_dim, encoder_hidden_dim, pool_mlp_dim, bottleneck_dim)
        self.context_mlp = mlp(encoder_hidden_dim + bottleneck_dim, [mlp_dim], decoder_hidden_dim - noise_dim, activation="relu",
                               final_activation=True)
        self.decoder_embedding = nn.Linear(2, embedding_dim)
        self.decoder = nn.LSTMCell(embedding_dim, decoder_hidden_dim)
        self.hidden2pos = nn.Linear(decoder_hidden_dim, 2)
        if pool_every_timestep:
            self.decoder_pool_net = PoolHiddenNet(embedding_dim, decoder_hidden_dim, pool_mlp_dim, bottleneck_dim)
            self.decoder_mlp = mlp(decoder_hidden_dim + bottleneck_dim, [mlp_dim], decoder_hidden_dim, activation="relu",
                                   final_activation=True)
        self.apply(_kaiming_linear)

    def inputs(self, batch: Batch) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor | None]:
        """The encoder's view of the agents: positions ``[B, A, S, 2]`` (m), flags ``[B, A, S]``, LSTM inputs
        ``[B, A, L, 2]`` with their ``defined`` flags ``[B, A, L]``, and the targets' world headings ``[B]`` that
        rotate them (None in the actor frame). ``input_frame="actor"``: actor-frame positions, the ``L = S - 1``
        velocities (m/s, `masked_velocities`); ``"sgan"``: world axes, the ``L = S`` step displacements (m)
        starting with 0 (`sgan_frame_inputs`)."""
        pos, valid = agent_tracks(batch)
        times = history_times(pos.shape[2], self.history_dt)
        if self.input_frame == "actor":
            return pos, valid, *masked_velocities(pos, valid, times), None
        _, heading = batch.actor_frames(by="SocialGANGenerator(input_frame='sgan')")
        world, steps, defined = sgan_frame_inputs(pos, valid, times, heading.to(pos))
        return world, valid, steps, defined, heading.to(pos)

    def window_members(self, batch: Batch) -> Tensor | None:
        """``[B]`` window indices when every sample's agents are exactly its window's samples in the batch
        (`scgan_zoo.models.social_agents.whole_window_index`) and the inputs are the same in every sample a
        pedestrian appears in (sgan's frame, pooling once); else None."""
        if self.input_frame != "sgan" or self.pool_every_timestep:
            return None
        return whole_window_index(batch)

    def encode(self, batch: Batch) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """Noise-free part: decoder context ``[B, Q, Hd - noise_dim]``, last LSTM input (velocity, or step
        displacement in the sgan frame) ``[B, Q, 2]``, positions at t_c ``[B, Q, 2]``, active ``[B, Q]`` of the
        agents that are decoded: all ``A`` with ``pool_every_timestep``, else the target alone (``Q = 1``).

        In sgan's frame, with batches of whole windows (`window_members`), every pedestrian is the target of one
        sample of the batch, and its LSTM inputs (world-axis step displacements) are the same in every sample
        it appears in: so each is encoded once, as its own sample's target, and pooled over its window's
        samples (`PoolHiddenNet.pool_groups` at their t_c positions), as sgan encodes each pedestrian of a
        sequence once. The same function as encoding every sample's agents (up to float rounding of the frame
        transforms), ``1 + N`` times fewer LSTM rows."""
        windows = self.window_members(batch)
        if windows is not None:
            return self._encode_windows(batch, windows)
        pos, valid, vel, defined, _ = self.inputs(batch)
        B, A, S, _ = pos.shape
        emb = self.encoder_embedding(vel)
        h = pos.new_zeros(B, A, self.encoder.hidden_size)
        c = torch.zeros_like(h)
        last_vel = torch.zeros_like(pos[:, :, 0])
        for t in range(vel.shape[2]):
            h, c = masked_lstm_step(self.encoder, emb[:, :, t], h, c, defined[:, :, t])
            last_vel = torch.where(defined[:, :, t, None], vel[:, :, t], last_vel)
        active = valid[:, :, -1].clone()
        active[:, 0] = True  # the target's t_c position is the frame origin by construction
        end_pos = pos[:, :, -1]
        # Pool-once decoding only rolls the target out (`forward`), so only its pooled vector is needed.
        Q = A if self.pool_every_timestep else 1
        pooled = self.pool_net(h, end_pos, active, queries=Q)
        context = self.context_mlp(torch.cat((h[:, :Q], pooled), dim=-1))
        return context, last_vel[:, :Q], end_pos[:, :Q], active[:, :Q]

    def _encode_windows(self, batch: Batch, windows: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """`encode` of the targets alone, pooled over their windows (see there)."""
        hist, hist_valid = batch.history[:, None, :, :2], batch.history_valid[:, None]
        origin, heading = batch.actor_frames(by="SocialGANGenerator")
        origin, heading = origin.to(hist), heading.to(hist)
        pos = torch.where(hist_valid[..., None], hist, torch.zeros_like(hist))
        _, steps, defined = sgan_frame_inputs(pos, hist_valid, history_times(pos.shape[2], self.history_dt), heading)
        emb = self.encoder_embedding(steps[:, 0])  # [B, S, E]
        h = pos.new_zeros(len(batch), self.encoder.hidden_size)
        c = torch.zeros_like(h)
        last = torch.zeros_like(pos[:, 0, 0])
        for t in range(emb.shape[1]):
            h, c = masked_lstm_step(self.encoder, emb[:, t], h, c, defined[:, 0, t])
            last = torch.where(defined[:, 0, t, None], steps[:, 0, t], last)
        pooled = self.pool_net.pool_groups(h, origin, windows.to(h.device))
        context = self.context_mlp(torch.cat((h, pooled), dim=-1))
        active = torch.ones(len(batch), 1, dtype=torch.bool, device=h.device)
        return context[:, None], last[:, None], torch.zeros_like(last)[:, None], active

    def draw_noise(self, batch: Batch, num_samples: int, like: Tensor) -> Tensor:
        """``[B, num_samples, noise_dim]`` standard normal noise (``like``'s device and dtype): one draw per sample
        (``noise_mix="sample"``), or one per window of the batch (``"window"``), the same for all its samples."""
        if num_samples < 1:
            raise ValueError(f"SocialGANGenerator: num_samples must be >= 1, got {num_samples}")
        if self.noise_mix == "sample":
            return torch.randn(len(batch), num_samples, self.noise_dim, device=like.device, dtype=like.dtype)
        windows = batch.window_index(by="SocialGANGenerator(noise_mix='window')").to(like.device)
        z = torch.randn(int(windows.max()) + 1, num_samples, self.noise_dim, device=like.device, dtype=like.dtype)
        return z[windows]

    def forward(self, batch: Batch, num_samples: int = 1, noise: Tensor | None = None) -> Tensor:
        """``[B, K, T, 2]`` target futures (actor frame, m). ``noise [B, K, noise_dim]`` sets K; when
        None, ``num_samples`` fresh Gaussian draws are made (`draw_noise`: per sample, or per window with
        ``noise_mix="window"``; shared by a sample's agents). Reads ``batch.history``, ``batch.neighbors`` and
        their flags (and ``batch.meta``'s windows / world headings for those options)."""
        context, last_vel, pos, active = self.encode(batch)
        B = context.shape[0]
        if noise is None:
            noise = self.draw_noise(batch, num_samples, context)
        else:
            if noise.dim() != 3 or noise.shape[0] != B or noise.shape[2] != self.noise_dim:
                raise ValueError(
                    f"SocialGANGenerator: noise must be [B={B}, K, noise_dim={self.noise_dim}], got {tuple(noise.shape)}"
                )
            if num_samples not in (1, noise.shape[1]):
                raise ValueError(f"SocialGANGenerator: num_samples={num_samples} but noise has K={noise.shape[1]}")
            noise = noise.to(context)
        K = noise.shape[1]
        A = context.shape[1]  # agents decoded (`encode`)

        def expand(x: Tensor) -> Tensor:  # [B, ...] -> [B * K, ...], sample-major
            return x[:, None].expand(B, K, *x.shape[1:]).reshape(B * K, *x.shape[1:])

        h = torch.cat((expand(context), noise.reshape(B * K, 1, -1).expand(-1, A, -1)), dim=-1)
        c = torch.zeros_like(h)
        x, q, active = self.decoder_embedding(expand(last_vel)), expand(pos), expand(active)
        targets = []
        for _ in range(self.future_steps):
            h, c = masked_lstm_step(self.decoder, x, h, c, active)
            disp = self.hidden2pos(h)
            q = q + disp * active[..., None].to(disp.dtype)
            targets.append(q[:, 0])
            if self.pool_every_timestep:
                pooled = self.decoder_pool_net(h, q, active)
                h = torch.where(active[..., None], self.decoder_mlp(torch.cat((h, pooled), dim=-1)), h)
            x = self.decoder_embedding(disp if self.input_frame == "sgan" else disp / self.future_dt)
        out = torch.stack(targets, dim=1).view(B, K, self.future_steps, 2)
        if self.input_frame == "sgan":  # world axes -> the actor frame of each target
            _, heading = batch.actor_frames(by="SocialGANGenerator(input_frame='sgan')")
            out = rotate(out, -heading.to(out))
        return out

    def sample(self, batch: Batch, num_samples: int = 1) -> Tensor:
        return self(batch, num_samples=num_samples)


class SocialGANCritic(nn.Module):
    """Social-GAN's critic: ``(batch, traj [B, T, 2]) -> scores [B]``.

    The target's history (``history``/``history_valid``) and ``traj`` (masked by
    ``batch.future_valid`` when present) form one sequence of LSTM inputs (velocities, `masked_velocities`,
    or sgan's step displacements with ``input_frame="sgan"``), embedded and run through an LSTM
    (`plain_lstm_cell`, twice differentiable). ``pooling="local"`` (sgan's ``d_type='local'``, the default):
    an MLP ``[hidden_dim, mlp_dim, 1]`` scores the last hidden state. ``pooling="global"`` (sgan's
    ``d_type='global'``, the released SGAN-20VP-20 models'): the last hidden states of all samples of a
    window (``Batch.meta["window"]``; ``traj`` holds every sample's trajectory, so a batch of whole windows
    scores each pedestrian with all the window's futures) are pooled as `PoolHiddenNet` pools (MLP
    ``[embedding_dim + hidden_dim, pool_mlp_dim, hidden_dim]``, max over the window), with the relative
    positions of the pedestrians' first observed points (sgan pools at ``traj[0]``; in the actor frame they
    are turned into each query's frame), and the MLP scores the pooled vector.
    """

    def __init__(
        self,
        embedding_dim: int = 16,
        hidden_dim: int = 64,
        mlp_dim: int = 64,
        time_layout: TimeLayout | None = None,
        pooling: Literal["local", "global"] = "local",
        pool_mlp_dim: int = 512,
        input_frame: Literal["actor", "sgan"] = "actor",
    ) -> None:
        super().__init__()
        check_positive("SocialGANCritic", embedding_dim=embedding_dim, hidden_dim=hidden_dim, mlp_dim=mlp_dim,
                       pool_mlp_dim=pool_mlp_dim)
        if pooling not in ("local", "global"):
            raise ValueError(f"SocialGANCritic: pooling must be 'local' or 'global', got {pooling!r}")
        check_input_frame("SocialGANCritic", input_frame)
        self.pooling, self.input_frame = pooling, input_frame
        self.time_layout = time_layout or PAPER_LAYOUT
        self.history_dt = float(self.time_layout.history_dt)
        self.future_dt = float(self.time_layout.future_dt)
        self.spatial_embedding = nn.Linear(2, embedding_dim)
        self.encoder = nn.LSTMCell(embedding_dim, hidden_dim)
        if pooling == "global":  # sgan: PoolHiddenNet(h_dim, bottleneck h_dim), its hidden layer 512
            self.pool_net = PoolHiddenNet(embedding_dim, hidden_dim, pool_mlp_dim, hidden_dim)
        self.classifier = mlp(hidden_dim, [mlp_dim], 1, activation="relu")
        self.apply(_kaiming_linear)

    def forward(self, batch: Batch, traj: Tensor) -> Tensor:
        hist, hist_valid = batch.require("history", "history_valid", by=type(self).__name__)
        B, S = hist.shape[:2]
        if traj.dim() != 3 or traj.shape[0] != B or traj.shape[2] != 2:
            raise ValueError(f"SocialGANCritic: traj must be [B={B}, T, 2], got {tuple(traj.shape)}")
        T = traj.shape[1]
        fut_valid = batch.future_valid
        if fut_valid is None:
            fut_valid = torch.ones(B, T, dtype=torch.bool, device=traj.device)
        elif tuple(fut_valid.shape) != (B, T):
            raise ValueError(f"Batch.future_valid must be [{B}, {T}] to match traj, got {tuple(fut_valid.shape)}")
        hist_pos = torch.where(hist_valid[..., None], hist[..., :2], torch.zeros_like(hist[..., :2]))
        pos = torch.cat((hist_pos.to(traj), traj), dim=1)
        valid = torch.cat((hist_valid, fut_valid), dim=1)
        times = torch.cat((history_times(S, self.history_dt), torch.arange(1, T + 1) * self.future_dt))
        heading = None
        if self.input_frame == "sgan" or self.pooling == "global":
            origin, heading = batch.actor_frames(by=f"SocialGANCritic(input_frame={self.input_frame!r}, "
                                                    f"pooling={self.pooling!r})")
            origin, heading = origin.to(traj), heading.to(traj)
        if self.input_frame == "sgan":
            _, vel, defined = sgan_frame_inputs(pos, valid, times, heading)
        else:
            vel, defined = masked_velocities(pos, valid, times)
        emb = self.spatial_embedding(vel)
        h = traj.new_zeros(B, self.encoder.hidden_size)
        c = torch.zeros_like(h)
        for t in range(emb.shape[1]):
            h_new, c_new = plain_lstm_cell(self.encoder, emb[:, t], (h, c))
            u = defined[:, t, None]
            h, c = torch.where(u, h_new, h), torch.where(u, c_new, c)
        if self.pooling == "global":
            # the first observed point of each pedestrian in the world (rows without one: its t_c point, 0)
            first = torch.argmax(valid.to(torch.int8), dim=1)
            start = origin + rotate(pos[torch.arange(B, device=pos.device), first], heading)
            windows = batch.window_index(by="SocialGANCritic(pooling='global')").to(traj.device)
            h = self.pool_net.pool_groups(h, start, windows, angle=heading if self.input_frame == "actor" else None)
        return self.classifier(h).squeeze(-1)


class SocialGAN(GANModel):
    """Social-GAN: `SocialGANGenerator` + `SocialGANCritic` (``.generator``, ``.critic``).

    Args:
        embedding_dim, encoder_hidden_dim, decoder_hidden_dim, mlp_dim, bottleneck_dim,
            pool_mlp_dim, noise_dim, pool_every_timestep: generator (see `SocialGANGenerator`).
        critic_embedding_dim, critic_hidden_dim, critic_mlp_dim: critic (see `SocialGANCritic`).
        time_layout: the data's `TimeLayout` (None: the paper's).
        noise_mix: the generator's noise draws, ``"sample"`` (default) or ``"window"`` (sgan's global noise).
        critic_pooling: ``"local"`` (default, sgan's ``d_type='local'``) or ``"global"`` (``d_type='global'``,
            the released SGAN-20VP-20 models'; needs batches of whole windows, ``data.batch_by: window``); its
            pooling module's hidden layer is ``pool_mlp_dim`` wide, as the generator's.
        input_frame: both networks' inputs, ``"actor"`` (default) or ``"sgan"`` (world axes, step displacements).
    """

    def __init__(
        self,
        embedding_dim: int = 16,
        encoder_hidden_dim: int = 32,
        decoder_hidden_dim: int = 32,
        mlp_dim: int = 64,
        bottleneck_dim: int = 32,
        pool_mlp_dim: int = 512,
        noise_dim: int = 8,
        pool_every_timestep: bool = False,
        critic_embedding_dim: int = 16,
        critic_hidden_dim: int = 64,
        critic_mlp_dim: int = 64,
        time_layout: TimeLayout | None = None,
        noise_mix: Literal["sample", "window"] = "sample",
        critic_pooling: Literal["local", "global"] = "local",
        input_frame: Literal["actor", "sgan"] = "actor",
    ) -> None:
        layout = time_layout or PAPER_LAYOUT
        super().__init__(
            generator=SocialGANGenerator(
                embedding_dim=embedding_dim,
                encoder_hidden_dim=encoder_hidden_dim,
                decoder_hidden_dim=decoder_hidden_dim,
                mlp_dim=mlp_dim,
                bottleneck_dim=bottleneck_dim,
                pool_mlp_dim=pool_mlp_dim,
                noise_dim=noise_dim,
                pool_every_timestep=pool_every_timestep,
                time_layout=layout,
                noise_mix=noise_mix,
                input_frame=input_frame,
            ),
            critic=SocialGANCritic(
                embedding_dim=critic_embedding_dim,
                hidden_dim=critic_hidden_dim,
                mlp_dim=critic_mlp_dim,
                time_layout=layout,
                pooling=critic_pooling,
                pool_mlp_dim=pool_mlp_dim,
                input_frame=input_frame,
            ),
        )
        self.time_layout = layout


SOCIAL_GAN_TINY = {"noise_dim": 4, "pool_mlp_dim": 16, "encoder_hidden_dim": 8, "decoder_hidden_dim": 8, "mlp_dim": 16,
                   "critic_hidden_dim": 8, "critic_mlp_dim": 8}
"""The small variant of both entries (`scgan_zoo.models.registry.tiny_args`)."""


@register_model(tiny=SOCIAL_GAN_TINY)
def social_gan(**kwargs: Any) -> SocialGAN:
    """Social-GAN (Gupta et al. 2018): LSTM encoder-decoder + PoolHiddenNet generator, LSTM critic."""
    return SocialGAN(**kwargs)


SGAN_20VP_20 = {"bottleneck_dim": 8, "critic_hidden_dim": 48}
"""Where the released SGAN-20VP-20 checkpoints differ from `SocialGAN`'s defaults (``--bottleneck_dim 8``,
``--encoder_h_dim_d 48``; the other network sizes are the defaults). Source: the arguments stored in the
released checkpoints as a public reproduction lists them; the training settings that go with them
(BCE loss, Adam 1e-4 / 1e-3, 1 : 1 steps, generator clipping 2.0, variety loss best of 20) are in
``configs/models/social_gan_20vp20.yaml``. Their critic is sgan's ``d_type='global'`` (pooling over the
other pedestrians' futures); this entry's is ``'local'`` (its checkpoints were trained so), the
``social_gan_20vp20_released`` entry has the global one."""

SGAN_RELEASED = {"noise_mix": "window", "critic_pooling": "global", "input_frame": "sgan"}
"""How sgan's code trained the released models, beyond their sizes (`SGAN_20VP_20`): ``noise_mix_type='global'``
(one noise draw per window), ``d_type='global'`` and its input frame (world axes, step displacements); with
batches of whole windows (``data.batch_by: window``) and the per-window variety loss, in
``configs/models/social_gan_20vp20_released.yaml``."""


@register_model(tiny=SOCIAL_GAN_TINY)
def social_gan_20vp20(**kwargs: Any) -> SocialGAN:
    """Social-GAN as the released SGAN-20VP-20 models: pooling module, bottleneck 8, critic hidden 48."""
    return SocialGAN(**{**SGAN_20VP_20, **kwargs})


@register_model(tiny=SOCIAL_GAN_TINY)
def social_gan_20vp20_released(**kwargs: Any) -> SocialGAN:
    """`social_gan_20vp20` with sgan's global noise, global critic and input frame (`SGAN_RELEASED`): the
    network of the released SGAN-20VP-20 models; it needs windowed data (``meta["window"]``, ``data ethucy``)."""
    return SocialGAN(**{**SGAN_20VP_20, **SGAN_RELEASED, **kwargs})


# Its pretrained checkpoints: one per ETH/UCY leave-one-out scene (`benchmarks/eth_ucy.py --export`), each
# trained on the other four scenes' train split, selected on their val split, with the test metrics of the
# held-out scene measured from the file (ADE / FDE in m, best of 20: Social-GAN's window convention with one
# noise draw per window and sample, and per pedestrian).
_ETH_UCY_CHECKPOINTS: dict[str, tuple[str, int, dict[str, float]]] = {  # scene: (sha256, selected step, metrics)
    "eth": ("d41a81dbcd4caec3016b016dfa7c11f52db65a01062b8d519743e35b17942c71", 1750,
              {"ade": 0.795, "fde": 1.399, "ade_per_actor": 0.718, "fde_per_actor": 1.248}),
    "hotel": ("d2544989dfade11a10d510f35556222e3ea88fed98b0a46b8818e05d4bdf72f2", 2000,
              {"ade": 0.379, "fde": 0.687, "ade_per_actor": 0.277, "fde_per_actor": 0.472}),
    "zara1": ("f0e18862dbc5c29347b819e04708241a8f256bcb5f929633964747425dd5ca4e", 1750,
              {"ade": 0.525, "fde": 1.044, "ade_per_actor": 0.361, "fde_per_actor": 0.639}),
    "zara2": ("50b19c74ef70ccb2b46e888467989aa8c4a66588743682ea9b636dfa566967d0", 1000,
              {"ade": 0.430, "fde": 0.801, "ade_per_actor": 0.297, "fde_per_actor": 0.498}),
    "univ": ("f21a2d7739603a789bf83c79bbe015349981df16eb09d3152e83b8b7cf61c1e2", 1750,
              {"ade": 0.632, "fde": 1.226, "ade_per_actor": 0.349, "fde_per_actor": 0.613}),
}
for _scene, (_sha, _step, _metrics) in _ETH_UCY_CHECKPOINTS.items():
    register_pretrained(PretrainedCfg(
        name=f"social_gan_20vp20.eth_ucy_{_scene}",
        sha256=_sha,
        task="scgan_zoo.tasks.TrajectoryGAN",
        trained_on=f"ETH/UCY leave-one-out with {_scene.upper()} held out (`data ethucy`): the other four scenes' "
                   "train split, batches of 64 pedestrians, 2-core CPU, one thread",
        config="configs/models/social_gan_20vp20.yaml via benchmarks/eth_ucy.py --steps 2000 --val-every 250 "
               f"--val-batches 20 (run record: benchmarks/results/eth_ucy/runs/{_scene}.social_gan_20vp20.json)",
        generator_steps=_step,
        metrics=_metrics,
        notes="Social-GAN with the SGAN-20VP-20 settings (sgan's variety loss, BCE, Adam 1e-4 / 1e-3), the checkpoint "
              "with the lowest validation per-pedestrian min@20 ADE of 8 taken every 250 of 2000 training batches "
              "(the released models: 9012 iterations of 64 windows). Pedestrian layout: 8 observed and 12 predicted "
              "steps 0.4 s apart, no map. Its critic is sgan's 'local' one (the released models use 'global') and "
              "its variety loss is best of 20 per pedestrian (sgan's per window); see the model card.",
    ))
