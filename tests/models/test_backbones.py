"""Shared encoders: history vector, BatchNorm replacement, double-differentiable activations, DCGAN stack."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from scgan_zoo.models.backbones import (
    POSITION_SCALE,
    DCGANEncoder,
    TimmEncoder,
    history_feature_dim,
    history_features,
    make_double_differentiable,
    replace_batchnorm,
)
from scgan_zoo.models.layers import mlp


def test_history_features_zeroes_invalid_steps_and_appends_flags() -> None:
    hist = torch.arange(2 * 3 * 2, dtype=torch.float32).reshape(2, 3, 2) + 1
    valid = torch.tensor([[True, False, True], [False, False, True]])
    out = history_features(hist, valid)
    expected = torch.tensor(
        [
            [1, 2, 0, 0, 5, 6, 1, 0, 1],
            [0, 0, 0, 0, 11, 12, 0, 0, 1],
        ],
        dtype=torch.float32,
    )
    assert out.shape == (2, history_feature_dim(3, 2))
    expected[:, :6] /= POSITION_SCALE  # two entries per state: scaled as positions
    torch.testing.assert_close(out, expected)


def test_history_features_rejects_mismatched_flags() -> None:
    with pytest.raises(ValueError, match="history_valid"):
        history_features(torch.zeros(2, 5, 6), torch.ones(2, 4, dtype=torch.bool))


def test_replace_batchnorm_gives_per_sample_groupnorm() -> None:
    enc = TimmEncoder("mobilenetv3_small_050", in_chans=4, norm="layer")
    assert not any(isinstance(m, nn.modules.batchnorm._BatchNorm) for m in enc.modules())
    assert any(isinstance(m, nn.GroupNorm) and m.num_groups == 1 for m in enc.modules())
    x = torch.randn(3, 4, 32, 32)
    out = enc(x)
    assert out.shape == (3, enc.out_features)
    # No coupling across the batch: sample 0 alone gives the same features.
    torch.testing.assert_close(enc(x[:1]), out[:1], atol=1e-5, rtol=1e-4)


def test_timm_encoder_interface_and_map_size_leave_batchnorm_alone() -> None:
    enc = TimmEncoder("mobilenetv3_small_050", in_chans=3)
    stats = {k: v.clone() for k, v in enc.state_dict().items()}
    assert enc.feature_map_size((64, 48)) == (2, 2) and enc.training
    assert all(torch.equal(v, enc.state_dict()[k]) for k, v in stats.items())
    x = torch.randn(2, 3, 64, 48)
    enc.eval()
    feats = enc.forward_features(x)
    assert feats.shape == (2, enc.out_features, 2, 2)
    torch.testing.assert_close(enc(x), feats.mean(dim=(2, 3)))


def test_replace_batchnorm_plain_module_matches_groupnorm_reference() -> None:
    net = nn.Sequential(nn.Conv2d(2, 4, 3), nn.BatchNorm2d(4))
    replace_batchnorm(net)
    assert isinstance(net[1], nn.GroupNorm)
    x = torch.randn(2, 2, 6, 6)
    y = net[0](x)
    ref = (y - y.mean(dim=(1, 2, 3), keepdim=True)) / torch.sqrt(y.var(dim=(1, 2, 3), unbiased=False, keepdim=True) + 1e-5)
    torch.testing.assert_close(net(x), ref, atol=1e-5, rtol=1e-4)


def test_make_double_differentiable_keeps_values_and_allows_double_backward() -> None:
    net = nn.Sequential(nn.Hardswish(), nn.Hardsigmoid())
    x = torch.linspace(-5, 5, 41, dtype=torch.float64)
    ref = net(x)
    make_double_differentiable(net)
    assert not any(isinstance(m, (nn.Hardswish, nn.Hardsigmoid)) for m in net.modules())
    torch.testing.assert_close(net(x), ref)
    # Points away from the kinks at +-3, where the functions are smooth.
    xs = torch.tensor([-4.0, -1.3, 0.2, 2.1, 4.5], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradgradcheck(lambda t: net(t * t), (xs,))


def test_timm_encoder_rejects_unknown_name_and_norm() -> None:
    with pytest.raises(ValueError, match="not_a_backbone"):
        TimmEncoder("not_a_backbone")
    with pytest.raises(ValueError, match="norm"):
        TimmEncoder("mobilenetv3_small_050", norm="group")  # type: ignore[arg-type]


@pytest.mark.parametrize("norm", ["none", "layer", "instance"])
def test_dcgan_encoder_halves_per_block_and_doubles_channels(norm: str) -> None:
    enc = DCGANEncoder(5, base_channels=4, num_blocks=3, norm=norm)  # type: ignore[arg-type]
    convs = [m for m in enc.modules() if isinstance(m, nn.Conv2d)]
    assert [c.out_channels for c in convs] == [4, 8, 16]
    assert all(c.kernel_size == (4, 4) and c.stride == (2, 2) for c in convs)
    assert all(m.negative_slope == 0.2 for m in enc.modules() if isinstance(m, nn.LeakyReLU))
    x = torch.randn(2, 5, 32, 24)
    out = enc.forward_features(x)
    assert out.shape == (2, 16, 4, 3) and enc.out_features == 16 and enc.feature_map_size((32, 24)) == (4, 3)
    torch.testing.assert_close(enc(x), out.mean(dim=(2, 3)))


def test_dcgan_encoder_first_block_unnormalised_unless_asked() -> None:
    def norms(enc: DCGANEncoder) -> int:
        return sum(isinstance(m, nn.GroupNorm) for m in enc.modules())

    assert norms(DCGANEncoder(3, 4, 3, "layer")) == 2
    assert norms(DCGANEncoder(3, 4, 3, "layer", norm_first=True)) == 3
    with pytest.raises(ValueError, match="norm"):
        DCGANEncoder(3, 4, 2, "batch")  # type: ignore[arg-type]


def test_mlp_layout() -> None:
    net = mlp(7, (5, 3), 2)
    linears = [m for m in net if isinstance(m, nn.Linear)]
    assert [(m.in_features, m.out_features) for m in linears] == [(7, 5), (5, 3), (3, 2)]
    assert isinstance(net[-1], nn.Linear)
