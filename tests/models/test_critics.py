"""Critics: score shapes, double differentiability (WGAN-GP), no BatchNorm, what each one sees."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
import torch
from torch import nn

from scgan_zoo.batch import Batch
from scgan_zoo.geometry import RasterGeometry
from scgan_zoo.models.backbones import DCGANEncoder, history_features, receptive_field
from scgan_zoo.models.critics import SceneCompliantCritic, TrajectoryCritic, critic_scorer
from scgan_zoo.models.layers import PlainLSTM
from scgan_zoo.schema import FUTURE_STEPS
from tests.conftest import TINY_RASTER


def sc_critic(**kwargs) -> SceneCompliantCritic:
    args = dict(geometry=TINY_RASTER, sigma=2.0, base_channels=4, num_blocks=3, state_channels=4)
    args.update(kwargs)
    return SceneCompliantCritic(**args)


def traj_critic(**kwargs) -> TrajectoryCritic:
    args = dict(hidden=(16,), lstm_hidden=8, head_hidden=(8,), scene_base_channels=4, scene_num_blocks=3,
                geometry=TINY_RASTER)
    args.update(kwargs)
    return TrajectoryCritic(**args)


CRITICS = {
    "sc_per_step": lambda: sc_critic(),
    "sc_max": lambda: sc_critic(occupancy="max"),
    "sc_no_scene": lambda: sc_critic(use_scene=False),
    "sc_instance_norm": lambda: sc_critic(norm="instance"),
    "sc_mnet": lambda: sc_critic(encoder="mobilenet", backbone="mobilenetv3_small_050"),
    "mlp_no_scene": lambda: traj_critic(),
    "mlp_concat_scene": lambda: traj_critic(use_scene=True),
    "mlp_concat_timm_scene": lambda: traj_critic(use_scene=True, scene_encoder="mobilenetv3_small_050"),
    "lstm_no_scene": lambda: traj_critic(trajectory_encoder="lstm"),
    "lstm_concat_scene": lambda: traj_critic(trajectory_encoder="lstm", use_scene=True),
}
SEES_SCENE = {"sc_per_step", "sc_max", "sc_instance_norm", "sc_mnet", "mlp_concat_scene", "mlp_concat_timm_scene",
              "lstm_concat_scene"}

TRAJ_INPUT_WEIGHT = {
    "sc": "stem.blocks.0.weight",
    "sc_mnet": "body.body.conv_stem.weight",
    "mlp": "encoder.0.weight",
    "lstm": "encoder.ih.weight",
}


@pytest.fixture(params=sorted(CRITICS))
def critic_case(request) -> tuple[str, nn.Module]:
    torch.manual_seed(0)
    return request.param, CRITICS[request.param]()


def test_scores_one_finite_value_per_sample(critic_case, make_batch) -> None:
    _, critic = critic_case
    batch = make_batch(batch_size=3)
    out = critic(batch, batch.future)
    assert out.shape == (3,) and torch.isfinite(out).all()


def test_no_batchnorm_and_no_coupling_across_the_batch(critic_case, make_batch) -> None:
    _, critic = critic_case
    assert not any(isinstance(m, nn.modules.batchnorm._BatchNorm) for m in critic.modules())
    batch = make_batch(batch_size=3)
    full = critic(batch, batch.future)
    one = batch[1:2]
    torch.testing.assert_close(critic(one, one.future), full[1:2], atol=1e-5, rtol=1e-4)


def test_gradient_penalty_backward_is_finite_and_reaches_trajectory_weights(critic_case, make_batch) -> None:
    _, critic = critic_case
    batch = make_batch(batch_size=3)
    traj = batch.future.clone().requires_grad_(True)
    (grad,) = torch.autograd.grad(critic(batch, traj).sum(), traj, create_graph=True)
    assert torch.isfinite(grad).all() and (grad.flatten(1).norm(dim=1) > 0).all()
    penalty = ((grad.flatten(1).norm(dim=1) - 1) ** 2).mean()
    penalty.backward()
    params = dict(critic.named_parameters())
    assert all(torch.isfinite(p.grad).all() for p in params.values() if p.grad is not None)
    # The weights that first see the trajectory get a non-zero penalty gradient. (Not every
    # parameter does: output biases never change d score / d traj, and neither do parameters that
    # enter only additively before a piecewise-linear head, like a concatenated scene encoder's.)
    name = critic_case[0]
    first = TRAJ_INPUT_WEIGHT[name.split("_")[0] if name != "sc_mnet" else name]
    assert params[first].grad is not None and params[first].grad.abs().sum() > 0, first


@pytest.mark.parametrize("name", ["sc_per_step", "sc_max", "lstm_no_scene", "mlp_concat_scene"])
def test_double_backward_matches_finite_differences(name: str, make_batch) -> None:
    torch.manual_seed(0)
    critic = CRITICS[name]().double()
    batch = make_batch(batch_size=2).apply(lambda v: v.double() if v.is_floating_point() else v)
    traj = batch.future.clone().requires_grad_(True)
    assert torch.autograd.gradgradcheck(lambda t: critic(batch, t), (traj,), atol=1e-5, rtol=1e-3)


def test_scene_dependence(critic_case, make_batch) -> None:
    name, critic = critic_case
    batch = make_batch(batch_size=3)
    other = replace(batch, raster=torch.rand(batch.raster.shape, generator=torch.Generator().manual_seed(7)))
    a, b = critic(batch, batch.future), critic(other, batch.future)
    if name in SEES_SCENE:
        assert not torch.allclose(a, b, atol=1e-6)
    else:
        torch.testing.assert_close(a, b, atol=0, rtol=0)


def test_history_dependence(critic_case, make_batch) -> None:
    _, critic = critic_case
    batch = make_batch(batch_size=3)
    moved = replace(batch, history=batch.history.clone())
    moved.history[:, :, 2] += 3.0  # other past speeds
    assert not torch.allclose(critic(batch, batch.future), critic(moved, batch.future), atol=1e-6)
    # Values at invalid steps are ignored.
    batch.history_valid[:, 0] = False
    junk = replace(batch, history=batch.history.clone())
    junk.history[:, 0] = 1e3
    torch.testing.assert_close(critic(junk, batch.future), critic(batch, batch.future))


def test_trajectory_dependence(critic_case, make_batch) -> None:
    _, critic = critic_case
    batch = make_batch(batch_size=3)
    shifted = batch.future + torch.tensor([0.0, 3.0])
    assert not torch.allclose(critic(batch, batch.future), critic(batch, shifted), atol=1e-6)


def test_max_occupancy_is_blind_to_time_order_per_step_is_not(make_batch) -> None:
    batch = make_batch(batch_size=3)
    traj = batch.future
    rev = traj.flip(1)
    torch.manual_seed(0)
    one_channel = sc_critic(occupancy="max")
    torch.testing.assert_close(one_channel(batch, rev), one_channel(batch, traj))
    torch.manual_seed(0)
    per_step = sc_critic(occupancy="per_step")
    assert not torch.allclose(per_step(batch, rev), per_step(batch, traj), atol=1e-6)
    # The LSTM baseline is order-sensitive too.
    lstm = traj_critic(trajectory_encoder="lstm")
    assert not torch.allclose(lstm(batch, rev), lstm(batch, traj), atol=1e-6)


def test_input_stack_channels_and_occupancy_peak_of_one(make_batch) -> None:
    batch = make_batch(batch_size=2)
    g = TINY_RASTER
    pixels = torch.tensor([[3.0, 5.0], [10.0, 20.0], [25.0, 16.0], [0.0, 31.0]] * 2)  # (row, col) centres
    traj = g.to_actor(pixels)[None].expand(2, -1, -1).clone()
    stack = sc_critic().input_stack(batch, traj)
    assert stack.shape == (2, 3 + FUTURE_STEPS, g.height, g.width)
    torch.testing.assert_close(stack[:, :3], batch.raster)
    occ = stack[:, 3:]
    # A point on a pixel centre gives exactly exp(0) = 1 there: density * 2 pi sigma^2.
    for t, (r, c) in enumerate(pixels.long().tolist()):
        torch.testing.assert_close(occ[:, t, r, c], torch.ones(2))
        assert float(occ[:, t].max()) <= 1.0 + 1e-6
    # Neighbour one pixel (2 m = sigma) away: exp(-1/2).
    torch.testing.assert_close(occ[:, 0, 4, 5], torch.full((2,), math.exp(-0.5)))
    one = sc_critic(occupancy="max", use_scene=False).input_stack(batch, traj)
    assert one.shape == (2, 1, g.height, g.width)
    torch.testing.assert_close(one[:, 0], occ.amax(dim=1))


def test_sc_critic_gradient_wrt_traj_pulls_each_point(make_batch) -> None:
    torch.manual_seed(0)
    critic = sc_critic()
    batch = make_batch(batch_size=3)
    traj = batch.future.clone().requires_grad_(True)
    critic(batch, traj).sum().backward()
    assert (traj.grad.norm(dim=-1) > 0).all()  # every point of every sample gets a gradient


def test_future_stride_rasterizes_every_nth_point_ending_at_the_last(make_batch) -> None:
    torch.manual_seed(0)
    batch = make_batch(batch_size=2)
    full, strided = sc_critic(), sc_critic(future_stride=2)
    assert (strided.in_chans, strided.seen_steps) == (3 + FUTURE_STEPS // 2, FUTURE_STEPS // 2)
    traj = batch.future.clone().requires_grad_(True)
    torch.testing.assert_close(strided.input_stack(batch, traj)[:, 3:], full.input_stack(batch, traj)[:, 3 + 1 :: 2])
    strided(batch, traj).sum().backward()
    seen = traj.grad.norm(dim=-1) > 0  # [B, T]: the critic's signal reaches the points it sees only
    assert seen[:, 1::2].all() and not seen[:, 0::2].any()
    with pytest.raises(ValueError, match="divide future_steps"):
        sc_critic(future_stride=3)  # 8 points: the last one would not be seen


def test_plain_lstm_matches_torch_lstm() -> None:
    torch.manual_seed(0)
    ours = PlainLSTM(5, 7)
    ref = nn.LSTM(5, 7, batch_first=True)
    with torch.no_grad():
        ref.weight_ih_l0.copy_(ours.ih.weight)
        ref.bias_ih_l0.copy_(ours.ih.bias)
        ref.weight_hh_l0.copy_(ours.hh.weight)
        ref.bias_hh_l0.copy_(ours.hh.bias)
    x = torch.randn(3, 6, 5)
    out, (h, c) = ours(x)
    ref_out, (ref_h, ref_c) = ref(x)
    torch.testing.assert_close(out, ref_out)
    torch.testing.assert_close(h, ref_h[0])
    torch.testing.assert_close(c, ref_c[0])


def test_bad_inputs_raise(make_batch) -> None:
    batch = make_batch(batch_size=2)
    critic = sc_critic()
    with pytest.raises(ValueError, match="traj"):
        critic(batch, batch.future[:, :4])
    with pytest.raises(ValueError, match="raster"):
        critic(replace(batch, raster=batch.raster[..., :16], raster_geometry=None), batch.future)
    with pytest.raises(ValueError, match="occupancy"):
        sc_critic(occupancy="mean")
    with pytest.raises(ValueError, match="encoder"):
        sc_critic(encoder="vit")
    with pytest.raises(ValueError, match="trajectory_encoder"):
        traj_critic(trajectory_encoder="gru")


def test_default_geometry_is_the_papers() -> None:
    critic = SceneCompliantCritic(num_blocks=2, base_channels=2)
    assert critic.geometry == RasterGeometry(300, 300, 0.2, (50, 150))
    assert critic.rasterizer.sigma == 2.0


# ---------------------------------------------------------------------- input scales and receptive field
# The CPU size of benchmarks/paper_tables.py --cpu-networks and the paper size of configs/models/scgan.yaml.
CPU_SIZE = dict(height=64, width=64, resolution=1.0, origin=(10, 32), noise_dim=8, backbone="mobilenetv3_small_050",
                generator_history_hidden=(64,), generator_decoder_hidden=(128,), critic_base_channels=16,
                critic_num_blocks=4, critic_state_channels=8)
PAPER_SIZE: dict = {}


def _straight_history(B: int, speed: float) -> torch.Tensor:
    """0.4 s of driving straight at ``speed`` (m/s) ending at the origin, heading +x."""
    h = torch.zeros(B, 5, 6)
    h[:, :, 0] = -speed * 0.1 * torch.arange(4, -1, -1)
    h[:, :, 2] = speed
    return h


def _trajectory_sensitivity(critic: nn.Module, geometry: RasterGeometry, speed: float, seed: int = 0) -> float:
    """Mean over a batch of |dD / d traj| for realistic 4 s trajectories near a constant-speed line."""
    g = torch.Generator().manual_seed(seed)
    B = 4
    batch = Batch(raster=torch.rand(B, 3, geometry.height, geometry.width, generator=g) * 0.5,
                  history=_straight_history(B, speed), history_valid=torch.ones(B, 5, dtype=torch.bool))
    t = torch.arange(1, FUTURE_STEPS + 1) * 0.5
    traj = torch.stack((10.0 * t, torch.zeros(FUTURE_STEPS)), -1).expand(B, -1, -1) + torch.randn(B, FUTURE_STEPS, 2, generator=g)
    traj = traj.clone().requires_grad_(True)
    (grad,) = torch.autograd.grad(critic(batch, traj).sum(), traj)
    return float(grad.flatten(1).norm(dim=1).mean())


@pytest.mark.parametrize("size", ["cpu", "paper"])
def test_sc_critic_trajectory_sensitivity_does_not_depend_on_the_state_units(size: str) -> None:
    # Raw states of ~10 m/s used to dominate the per-sample normalization after the fusion and divide the
    # trajectory's gradient by 10-14 (measured before the input scales); now within 2x, for three inits.
    from scgan_zoo.models import create_model

    kwargs = CPU_SIZE if size == "cpu" else PAPER_SIZE
    for seed in range(2 if size == "paper" else 3):
        torch.manual_seed(seed)
        model = create_model("scgan", **kwargs)
        realistic = _trajectory_sensitivity(model.critic, model.geometry, speed=10.0, seed=seed)
        zero = _trajectory_sensitivity(model.critic, model.geometry, speed=0.0, seed=seed)
        assert 0.5 <= realistic / zero <= 2.0, (seed, realistic, zero)


def test_receptive_field_of_conv_chains_by_hand() -> None:
    # Five DCGAN blocks (4x4, stride 2): 1 + 3 * (1 + 2 + 4 + 8 + 16) = 94 px.
    assert receptive_field(DCGANEncoder(3, 4, num_blocks=5)) == (94, 94)
    chain = nn.Sequential(nn.Conv2d(1, 1, 3), nn.Conv2d(1, 1, (5, 3), stride=2), nn.Conv2d(1, 1, 3, dilation=2))
    assert receptive_field(chain) == (1 + 2 + 4 + 2 * 2 * 2, 1 + 2 + 2 + 2 * 2 * 2)


def test_receptive_field_matches_the_gradient_support() -> None:
    # Independent check: the input pixels one output cell depends on, found by autograd.
    torch.manual_seed(0)
    net = DCGANEncoder(1, 2, num_blocks=3, norm="none")
    x = torch.randn(1, 1, 64, 64, requires_grad=True)
    out = net.forward_features(x)
    out[0, :, 4, 4].sum().backward()
    rows = torch.nonzero(x.grad[0, 0].abs().sum(dim=1)).flatten()
    assert int(rows.max() - rows.min() + 1) == receptive_field(net)[0] == 22


@pytest.mark.parametrize("name", ["scgan", "scgan_1channel", "scgan_no_scene", "scgan_mnet"])
def test_paper_size_sc_critics_see_the_whole_raster(name: str) -> None:
    from scgan_zoo.models import create_model

    critic = create_model(name).critic
    rows, cols = critic.receptive_field()
    assert rows >= critic.geometry.height and cols >= critic.geometry.width
    if critic.encoder_type == "dcgan":  # a pooled head would see 94 px (19 m) only
        assert receptive_field_pooled(critic) == (94, 94)


def receptive_field_pooled(critic: SceneCompliantCritic) -> tuple[int, int]:
    return receptive_field(critic.stem, critic.body)


@pytest.mark.parametrize("name", ["gan_concat_scene", "gan_lstm_concat_scene"])
def test_paper_size_baseline_scene_cnn_sees_the_whole_raster(name: str) -> None:
    from scgan_zoo.models import create_model

    critic = create_model(name).critic
    rows, cols = critic.scene_receptive_field()
    assert rows >= critic.geometry.height and cols >= critic.geometry.width


def test_full_map_head_relates_far_apart_pixels(make_batch) -> None:
    # With the full-map head, the score depends on every pixel of the raster, corners included.
    torch.manual_seed(0)
    critic = sc_critic(head="full")
    batch = make_batch(batch_size=1)
    raster = batch.raster.clone().requires_grad_(True)
    critic(replace(batch, raster=raster), batch.future).sum().backward()
    assert (raster.grad[0].abs().sum(dim=0) > 0).float().mean() > 0.9


# ------------------------------------------------------------------ condition / score against the stacked input
def stacked_reference(critic: nn.Module, batch: Batch, traj: torch.Tensor) -> torch.Tensor:
    """The critics' scores as they were computed before `condition` / `score`: the SC critic convolves the
    stacked scene + occupancy grids (`input_stack`) and the tiled states; the baseline critic runs its scene CNN
    on every call. An independent reference for the factored path."""
    history = batch.require("history", "history_valid", by="reference")
    if isinstance(critic, SceneCompliantCritic):
        x = critic.input_stack(batch, traj)
        states = critic.state_embed(history_features(*history).to(x.dtype))
        if critic.stem is not None:
            x = critic.stem_norm(critic.stem.forward_features(x))
        x = torch.cat((x, states[:, :, None, None].expand(-1, -1, *x.shape[2:])), dim=1)
        feats = critic.body.forward_features(x)
        if critic.head_type == "pool":
            feats = feats.mean(dim=(2, 3))
        return critic.head(feats).reshape(-1)
    if critic.trajectory_encoder == "mlp":
        feats = critic.encoder(torch.cat((history_features(*history).to(traj.dtype), traj.flatten(1) / 10.0), dim=1))
    else:
        _, (feats, _) = critic.encoder(critic._sequence(batch, traj))
    if critic.scene_net is not None:
        feats = torch.cat((feats, critic.scene_features(batch.raster.to(traj.dtype))), dim=1)
    return critic.head(feats).squeeze(1)


def _gp_grads(critic: nn.Module, score, traj: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
    """Score sum, its gradient w.r.t. ``traj`` (create_graph) and the parameter gradients of a WGAN-GP-like
    loss ``sum(score) + sum(|grad|^2)`` (first order + double backward)."""
    traj = traj.detach().requires_grad_(True)
    s = score(traj)
    (g,) = torch.autograd.grad(s.sum(), traj, create_graph=True)
    loss = s.sum() + g.square().sum()
    params = [p for p in critic.parameters() if p.requires_grad]
    return g, list(torch.autograd.grad(loss, params, allow_unused=True, materialize_grads=True))


# float64: the factored path only reorders sums, so it agrees to ~1e-12; float32: to its rounding.
TOLERANCES = {torch.float64: dict(rtol=1e-9, atol=1e-11), torch.float32: dict(rtol=1e-4, atol=1e-5)}


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32], ids=["float64", "float32"])
@pytest.mark.parametrize("name", [*CRITICS, "sc_stride2_pool"])
def test_condition_score_equals_stacked_input_path(make_batch, name: str, dtype: torch.dtype) -> None:
    torch.manual_seed(0)
    critic = (sc_critic(future_stride=2, head="pool") if name == "sc_stride2_pool" else CRITICS[name]()).to(dtype)
    batch = make_batch(batch_size=3).apply(lambda t: t.to(dtype) if t.is_floating_point() else t)
    traj = batch.future + torch.randn(batch.future.shape, generator=torch.Generator().manual_seed(1), dtype=dtype)
    tol = TOLERANCES[dtype]
    ref = stacked_reference(critic, batch, traj)
    torch.testing.assert_close(critic(batch, traj), ref, **tol)
    # several trajectory sets against one condition, as the training step scores real / fake / interpolates
    score = critic_scorer(critic, batch)
    sets = torch.stack((traj, 0.5 * traj, traj + 3.0))
    torch.testing.assert_close(score(sets), torch.stack([stacked_reference(critic, batch, t) for t in sets]), **tol)
    # gradients: w.r.t. the trajectory, and the parameters' through the double backward
    g, pg = _gp_grads(critic, score, traj)
    g_ref, pg_ref = _gp_grads(critic, lambda t: stacked_reference(critic, batch, t), traj)
    torch.testing.assert_close(g, g_ref, **tol)
    for a, b in zip(pg, pg_ref, strict=True):
        torch.testing.assert_close(a, b, **tol)


def test_scorer_of_a_critic_without_condition_calls_it_per_set(make_batch) -> None:
    batch = make_batch(batch_size=2)

    class Plain(nn.Module):
        calls = 0

        def forward(self, batch: Batch, traj: torch.Tensor) -> torch.Tensor:
            Plain.calls += 1
            return traj.square().sum(dim=(1, 2))

    sets = torch.randn(2, 3, 2, FUTURE_STEPS, 2)
    out = critic_scorer(Plain(), batch)(sets)
    assert Plain.calls == 6 and out.shape == (2, 3, 2)
    torch.testing.assert_close(out, sets.square().sum(dim=(-2, -1)))


def test_score_refuses_a_trajectory_of_another_batch_size(make_batch) -> None:
    critic = sc_critic()
    cond = critic.condition(make_batch(batch_size=3))
    with pytest.raises(ValueError, match=r"\[\.\.\., B=3, T=8, 2\]"):
        critic.score(cond, torch.zeros(2, FUTURE_STEPS, 2))
