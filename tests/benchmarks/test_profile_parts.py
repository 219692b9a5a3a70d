"""`benchmarks.profile_parts`: forward ranges, backward charged to the part that created each node, FLOPs."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch.profiler import ProfilerActivity, profile

from benchmarks.profile_parts import attribute, flops, part, shares


def test_backward_is_charged_to_the_creating_part_and_double_backward_to_the_penalty() -> None:
    x = torch.randn(4, 3, 16, 16, requires_grad=True)
    w = torch.randn(8, 3, 4, 4, requires_grad=True)
    v = torch.randn(8 * 8 * 8, 5, requires_grad=True)
    with profile(activities=[ProfilerActivity.CPU], with_flops=True) as prof:
        with part("conv"):
            y = F.conv2d(x, w, None, 2, 1)
        with part("head"):
            out = (y.flatten(1) @ v).square().sum()
        with part("penalty"):
            (g,) = torch.autograd.grad(out, x, create_graph=True)
            penalty = g.square().sum()
        with part("backward"):
            (out + penalty).backward()
    events = prof.events()
    ms = attribute(events)
    for name in ("conv", "head", "penalty", "conv.backward", "head.backward", "penalty.backward"):
        assert ms.get(name, 0) > 0, (name, ms)
    assert "backward.backward" not in ms or ms["backward.backward"] < ms["penalty.backward"]
    # every microsecond of the top-level ranges is charged once
    top = sum(e.time_range.elapsed_us() for e in events if e.name.startswith("part:") and e.cpu_parent is None) / 1e3
    assert abs(sum(ms.values()) - top) <= 0.02 * top + 0.05
    assert abs(sum(shares(ms).values()) - 1) < 1e-3
    # FLOPs: the forward conv (2 * outputs * Cin * k * k) and matmul (2 M N K), and the double backward's conv
    forward = 2 * (4 * 8 * 8 * 8) * 3 * 16 + 2 * 4 * 512 * 5
    counted = flops(events)
    assert counted >= forward
    assert counted == sum(e.flops for e in events if e.name in ("aten::conv2d", "aten::mm", "aten::addmm", "aten::bmm"))
