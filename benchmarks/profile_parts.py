"""Where a profiled piece of work spends its time: parts labelled by ``part:<name>`` ranges, backward included.

`part` opens a labelled range (``torch.profiler.record_function("part:<name>")``); `attribute` turns a
``torch.profiler.profile`` of work run inside such ranges into milliseconds per part:

* forward: each range's own time, without the ranges nested in it and without the autograd nodes it runs;
* backward: each autograd node run (``autograd::engine::evaluate_function: ...``) is charged to the part in which
  the operation that created the node ran (the profiler gives both the same sequence number), as
  ``<part>.backward``. A node created while a backward pass runs with ``create_graph=True`` (the WGAN-GP
  penalty's input gradient) belongs to the part that ran that pass, so its own backward is that part's double
  backward.

`flops` sums the profiler's FLOP estimates (``with_flops=True``) of the convolutions and matrix products, the
operations the profiler counts by their inputs' shapes, wherever they run (the double backward's convolutions
included); `top_ops` lists the operations with the most self time.
"""

from __future__ import annotations

import contextlib
from collections import defaultdict
from collections.abc import Iterator
from typing import Any

from torch.profiler import record_function

PREFIX = "part:"
ENGINE = "autograd::engine::evaluate_function: "
FLOP_OPS = ("aten::conv2d", "aten::mm", "aten::addmm", "aten::bmm", "aten::baddbmm")
"""The operations `flops` counts (the convolutions' and matrix products' entry points; nested calls of them,
e.g. ``aten::convolution`` under ``aten::conv2d``, carry no estimate of their own)."""


@contextlib.contextmanager
def part(name: str) -> Iterator[None]:
    """A labelled range for `attribute` (a no-op outside a profiler, bar the range's own microsecond)."""
    with record_function(PREFIX + name):
        yield


def _innermost(ranges: list[tuple[float, float, str]], t: float) -> str | None:
    """The label of the shortest range containing ``t`` (ranges nest, so that is the innermost)."""
    best, width = None, float("inf")
    for start, end, name in ranges:
        if start <= t <= end and end - start < width:
            best, width = name, end - start
    return best


def attribute(events: Any, unlabelled: str = "other") -> dict[str, float]:
    """Milliseconds per part (see the module docstring) of a profile's ``events()``. The values sum to the
    labelled ranges' total plus the backward run outside them (charged to its nodes' parts, or to
    ``<unlabelled>.backward``); forward work outside every range is not counted, so wrap the whole step in one."""
    events = list(events)
    ranges = [(e.time_range.start, e.time_range.end, e.name[len(PREFIX):]) for e in events if e.name.startswith(PREFIX)]
    # sequence number -> the part whose forward operation created that autograd node (the outermost op of a number)
    origin: dict[tuple[int, int], str] = {}
    for e in sorted(events, key=lambda e: e.time_range.start):
        if e.sequence_nr < 0 or e.name.startswith((ENGINE, PREFIX)):
            continue
        parent = e.cpu_parent
        if parent is not None and parent.name.startswith(ENGINE) and parent.sequence_nr == e.sequence_nr:
            continue  # the node's own backward function, run by the engine: not the op that created it
        origin.setdefault((e.thread, e.sequence_nr), _innermost(ranges, e.time_range.start) or unlabelled)
    ms: dict[str, float] = defaultdict(float)
    for e in events:
        if e.name.startswith(PREFIX):
            ms[e.name[len(PREFIX):]] += e.time_range.elapsed_us() / 1e3
    for e in events:
        parent = e.cpu_parent
        if e.name.startswith(PREFIX) and parent is not None and parent.name.startswith(PREFIX):
            ms[parent.name[len(PREFIX):]] -= e.time_range.elapsed_us() / 1e3
        if e.name.startswith(ENGINE) and (parent is None or not parent.name.startswith(ENGINE)):
            elapsed = e.time_range.elapsed_us() / 1e3
            # the node's forward part (a node of no recorded op, e.g. a gradient accumulator: the running part)
            fwd = origin.get((e.fwd_thread or e.thread, e.sequence_nr)) if e.sequence_nr >= 0 else None
            here = _innermost(ranges, e.time_range.start) or unlabelled
            ms[f"{fwd or here}.backward"] += elapsed
            if parent is not None and parent.name.startswith(PREFIX):
                ms[here] -= elapsed
    return {k: round(v, 3) for k, v in sorted(ms.items(), key=lambda kv: -kv[1])}


def shares(ms: dict[str, float]) -> dict[str, float]:
    """Each part's fraction of the total."""
    total = sum(ms.values()) or 1.0
    return {k: round(v / total, 4) for k, v in ms.items()}


def flops(events: Any) -> float:
    """The profiler's FLOP estimates of `FLOP_OPS` summed (needs ``profile(with_flops=True)``)."""
    return float(sum(e.flops or 0 for e in events if e.name in FLOP_OPS))


def top_ops(key_averages: Any, n: int = 12) -> dict[str, float]:
    """The ``n`` operations with the most self CPU time: name -> milliseconds."""
    rows = sorted(key_averages, key=lambda r: -r.self_cpu_time_total)[:n]
    return {r.key: round(r.self_cpu_time_total / 1e3, 3) for r in rows}
