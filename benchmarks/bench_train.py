"""Training throughput of `TrajectoryGAN`: generator samples per second, critic steps included. Prints JSON.

    python -m benchmarks.bench_train                         # the quickstart config, on the CPU
    python -m benchmarks.bench_train --config configs/models/scgan.yaml --device cuda   # paper size, GPU
    python -m benchmarks.bench_train --data data/quickstart --modes random all_keys lean in_memory

One *training sample* here is one actor in a generator update; with ``n_critic = 3`` each generator
update also consumes 3 critic batches, so ``samples/s = generator_steps * batch_size / seconds``
includes the critic's work. The model is built from the config exactly as ``python -m scgan_zoo fit``
builds it. ``--modes`` chooses where the batches come from, each timed in the same run:

* ``random``: one synthetic batch of the config's raster size, reused (the optimisation cost alone);
* ``all_keys``: real shards of ``--data`` through `TrajectoryDataModule`, decoding every key (what
  training batches did before the lean training keys: ``train_metric_data=True``);
* ``lean``: real shards, decoding only what training reads (the default);
* ``in_memory``: ``lean`` with the training split kept in memory (``in_memory=True``), after one
  untimed pass that fills it.

Fetching the batches (reading, decoding, collating, float conversion) is inside the timed loop. The first
``--warmup`` generator steps are not timed.

``--cpu-networks`` times the 2000-step tables' CPU size instead: ``configs/models/scgan.yaml`` (or ``--config``)
with `benchmarks.paper_tables.CPU_NETWORKS` and the tables' 64 x 64 raster at 1 m/px (origin (10, 32)), batch 32.

After the timing, one more generator step of the first ``--modes`` entry runs under the torch profiler
(``--no-profile``: not): ``profile.ms_per_generator_step`` charges its time to the parts of the step
(`benchmarks.profile_parts`): ``data``, ``generator`` (the critic steps' fakes), ``critic_condition`` (the batch's
part of the critic, once per critic step), ``critic_real`` / ``critic_fake`` / ``critic_interpolates`` (the
critic's calls of a critic step; ``.backward``: their backward, the interpolates' input gradient included),
``gradient_penalty`` (the penalty's own operations) and ``gradient_penalty.backward`` (its double backward),
``rasterizer`` (the trajectory rasterizer with the occupancy grids' convolution, nested in the critic calls),
``generator_step`` / ``critic_for_generator`` (the generator step's generator and critic) and their backward,
``optimizer``, and ``other`` (the rest); ``profile.shares`` are the fractions. ``profile.counted_gflop_per_generator_step`` sums the
profiler's FLOP estimates of the convolutions and matrix products (forward, and the double backward's, which run
as such; `profile_parts.FLOP_OPS`), ``profile.achieved_gflop_per_s`` divides them by the (unprofiled) timed
``seconds_per_generator_step``. Fewer counted FLOPs for the same losses is a saving, so compare checkouts by
samples/s, not FLOP/s.

The step is the task's own (`TrajectoryGAN.critic_losses`, `TrajectoryGAN.generator_losses`), with the other
network's parameters frozen in each step (`frozen`) as ``TrajectoryGAN.training_step``'s ``toggle_optimizer``
freezes them: the generator step computes no critic weight gradients (the task never computed them; this
benchmark did until the second pass of issue 23, so its earlier numbers overstate the generator step's cost).
``--no-toggle`` times the harness as before (the critic's weight gradients computed, then dropped by the next
``zero_grad``), to compare with those numbers; the generator's gradients and updates are the same either way.

``--variants`` times the same work in float32 (``fp32``), under bfloat16 autocast (``bf16``, as
``--trainer.precision bf16-mixed``), with the generator and critic scores compiled (``compiled``:
``TrajectoryGAN(compile_backend="inductor")``; the gradient penalty stays eager) and both
(``bf16_compiled``), on the first ``--modes`` entry; each variant after its own warm-up (compilation).

    python -m benchmarks.bench_train --config configs/models/scgan.yaml --device cuda --variants fp32 bf16 compiled
"""

from __future__ import annotations

import argparse
import contextlib
import json
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import torch

from benchmarks.common import REPO, environment, yaml_value
from benchmarks.profile_parts import attribute, flops, part, top_ops
from scgan_zoo.batch import Batch, DrivableRegions
from scgan_zoo.cli import cli_main
from scgan_zoo.schema import FUTURE_STEPS, HISTORY_STEPS, STATE_DIM

CPU_RASTER = dict(height=64, width=64, resolution=1.0, origin=[10.0, 32.0])
"""The 2000-step tables' raster (``paper_tables --raster 64 64 1.0 10 32``)."""
CPU_BATCH = 32

# variant -> (bfloat16 autocast, compile backend)
VARIANTS = {"fp32": (False, None), "bf16": (True, None), "compiled": (False, "inductor"), "bf16_compiled": (True, "inductor")}


def synthetic_batch(batch_size: int, height: int, width: int, field: tuple[int, int], device: torch.device) -> dict:
    g = torch.Generator().manual_seed(0)
    t = torch.arange(1, FUTURE_STEPS + 1) * 0.5
    speed = 5 + 5 * torch.rand(batch_size, 1, generator=g)
    history = torch.zeros(batch_size, HISTORY_STEPS, STATE_DIM)
    history[..., 0] = speed * torch.linspace(-0.4, 0, HISTORY_STEPS)
    history[..., 2] = speed
    batch = Batch(
        raster=torch.rand(batch_size, 3, height, width, generator=g),
        history=history,
        history_valid=torch.ones(batch_size, HISTORY_STEPS, dtype=torch.bool),
        future=torch.stack([speed * t, torch.zeros(batch_size, FUTURE_STEPS)], -1),
        future_valid=torch.ones(batch_size, FUTURE_STEPS, dtype=torch.bool),
        neighbors=torch.zeros(batch_size, 16, HISTORY_STEPS, STATE_DIM),
        neighbors_valid=torch.zeros(batch_size, 16, HISTORY_STEPS, dtype=torch.bool),
        drivable=DrivableRegions([b""] * batch_size, torch.zeros(batch_size, *field)),
    )
    return batch.to(device)


def batches(mode: str, args: argparse.Namespace, dm_hparams: dict, batch_size: int, height: int, width: int,
            device: torch.device):
    """An endless iterator of training batches for ``mode`` (see the module docstring)."""
    if mode == "random":
        batch = synthetic_batch(batch_size, height, width, (30, 20), device)
        while True:
            yield batch
    from scgan_zoo.data import TrajectoryDataModule

    dm = TrajectoryDataModule(root=str(args.data), batch_size=batch_size, num_workers=args.num_workers,
                              shuffle_buffer=dm_hparams.get("shuffle_buffer", 500), seed=0,
                              train_metric_data=mode == "all_keys", in_memory=mode == "in_memory")
    loader = dm.train_dataloader()
    if mode == "in_memory":
        for _ in loader:  # fill the cache (one epoch), untimed
            pass
    while True:
        for b in loader:
            yield b.to(device).to_float()


def cpu_network_args(args: argparse.Namespace) -> list[str]:
    """The command-line overrides of ``--cpu-networks`` (none without it)."""
    if not args.cpu_networks:
        return []
    from benchmarks.paper_tables import CPU_NETWORKS, MODEL_PREFIX, load_config

    model_cls = load_config(args.config)["model"]["init_args"]["model"]["class_path"].rsplit(".", 1)[1]
    if model_cls not in ("SCGAN", "BaselineGAN"):
        raise SystemExit(f"--cpu-networks: {args.config} is a {model_cls}, not a GAN with a raster (SCGAN, BaselineGAN)")
    overrides = {**CPU_NETWORKS[model_cls], **CPU_RASTER}
    return [a for k, v in overrides.items() for a in (MODEL_PREFIX + k, yaml_value(v))]


@contextlib.contextmanager
def labelled_critic(task: Any) -> Iterator[None]:
    """Label the critic's parts for the profile (see the module docstring): the calls of `critic_scorer` in
    their order (the batch's condition, real, fake, interpolates), the gradient penalty, the rasterizer and the
    critic's own calls (the generator step's). Patches instance attributes and the task module's scorer; undone
    on exit."""
    from scgan_zoo.tasks import gan

    critic, scorer, penalty = task.model.critic, gan.critic_scorer, task.gradient_penalty_fn
    patched: list[tuple[Any, str]] = []

    def wrap(obj: Any, name: str, label: str) -> None:
        fn = getattr(obj, name)

        def labelled(*a: Any, **k: Any) -> Any:
            with part(label):
                return fn(*a, **k)

        setattr(obj, name, labelled)
        patched.append((obj, name))

    def labelled_scorer(c: Any, batch: Any) -> Any:
        with part("critic_condition"):
            score = scorer(c, batch)
        names = iter(("critic_real", "critic_fake", "critic_interpolates"))

        def call(traj: torch.Tensor) -> torch.Tensor:
            with part(next(names, "critic_other")):
                return score(traj)

        return call

    wrap(critic, "forward", "critic_for_generator")
    wrap(task, "gradient_penalty_fn", "gradient_penalty")
    if hasattr(critic, "_grid_term"):
        wrap(critic, "_grid_term", "rasterizer")
    elif hasattr(critic, "rasterizer"):
        wrap(critic.rasterizer, "forward", "rasterizer")
    gan.critic_scorer = labelled_scorer
    try:
        yield
    finally:
        gan.critic_scorer = scorer
        for obj, name in patched:
            delattr(obj, name)
        task.gradient_penalty_fn = penalty


@contextlib.contextmanager
def frozen(*modules: torch.nn.Module, enabled: bool = True) -> Iterator[None]:
    """Set ``requires_grad=False`` on the parameters of ``modules`` (what Lightning's ``toggle_optimizer`` does
    to the other optimizer's parameters in `TrajectoryGAN`'s steps); restored on exit, each to its own value."""
    params = [p for m in modules for p in m.parameters()] if enabled else []
    before = [p.requires_grad for p in params]
    for p in params:
        p.requires_grad_(False)
    try:
        yield
    finally:
        for p, flag in zip(params, before, strict=True):
            p.requires_grad_(flag)


def profile_step(task: Any, generator_cycle: Callable[[], None], seconds_per_step: float) -> dict:
    """One generator step under the torch profiler (with FLOP estimates): its parts, their shares, the counted
    GFLOP and the FLOP rate at the unprofiled ``seconds_per_step``."""
    from torch.profiler import ProfilerActivity, profile

    with labelled_critic(task), profile(activities=[ProfilerActivity.CPU], with_flops=True) as prof, part("other"):
        generator_cycle()  # "other": the step outside the labelled parts (ground truth, loss sums, zero_grad)
    events = prof.events()
    ms = attribute(events)
    total = sum(ms.values()) or 1.0
    gflop = flops(events) / 1e9
    return {
        "ms_per_generator_step": ms,
        "shares": {k: round(v / total, 4) for k, v in ms.items()},
        "profiled_seconds": round(total / 1e3, 4),
        "counted_gflop_per_generator_step": round(gflop, 4),
        "achieved_gflop_per_s": round(gflop / seconds_per_step, 3),
        "top_ops_self_ms": top_ops(prof.key_averages()),
    }


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", type=Path, default=None,
                   help="default: configs/quickstart.yaml (with --cpu-networks: configs/models/scgan.yaml)")
    p.add_argument("--cpu-networks", action="store_true",
                   help="the tables' CPU networks (paper_tables.CPU_NETWORKS), 64 x 64 raster, batch 32")
    p.add_argument("--no-profile", action="store_true", help="skip the profiled step")
    p.add_argument("--no-toggle", action="store_true",
                   help="do not freeze the other network in each step (the harness before issue 23's second pass)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--batch-size", type=int, default=None, help="default: the config's")
    p.add_argument("--steps", type=int, default=5, help="timed generator steps")
    p.add_argument("--warmup", type=int, default=1)
    p.add_argument("--data", type=Path, default=None, help="a dataset (manifest + shards) for the shard modes")
    p.add_argument("--modes", nargs="+", default=["random"], choices=["random", "all_keys", "lean", "in_memory"])
    p.add_argument("--num-workers", type=int, default=0, help="dataloader workers of the shard modes")
    p.add_argument("--variants", nargs="+", default=["fp32"], choices=list(VARIANTS),
                   help="precision / compilation variants, timed on the first --modes entry")
    args = p.parse_args(argv)
    if any(m != "random" for m in args.modes) and args.data is None:
        p.error("--modes other than random need --data")

    if args.config is None:
        args.config = REPO / "configs" / ("models/scgan.yaml" if args.cpu_networks else "quickstart.yaml")
    cli = cli_main(["--config", str(args.config), "--trainer.logger", "false", *cpu_network_args(args)], run=False)
    task, dm = cli.model, cli.datamodule
    geom = getattr(task.model, "geometry", None)
    height, width = (geom.height, geom.width) if geom is not None else (300, 300)
    batch_size = args.batch_size or (CPU_BATCH if args.cpu_networks else dm.batch_size)
    device = torch.device(args.device)
    task.to(device).train()
    gen_opt, critic_opt = task.configure_optimizers()
    n_critic = task.hparams.n_critic
    toggle = not args.no_toggle
    source = iter(())

    def sync() -> None:
        if device.type == "cuda":
            torch.cuda.synchronize()

    def generator_cycle() -> None:
        # The work of TrajectoryGAN.training_step over n_critic batches (the task's loss methods), without the Trainer.
        for _ in range(n_critic):
            with part("data"):
                batch = next(source)
            real, weight = task._real_futures(batch)
            generator, _ = task._networks()
            with frozen(task.model.generator, enabled=toggle):
                with torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16):
                    with part("generator"), torch.no_grad():
                        fake = generator(batch, num_samples=1)[:, 0]
                    with part("critic_losses"):
                        critic_loss = task.critic_losses(batch, real, fake, weight)[0]
                critic_opt.zero_grad()
                with part("critic_backward"):
                    critic_loss.backward()
            with part("optimizer"):
                critic_opt.step()
        with frozen(task.model.critic, enabled=toggle):
            with torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16):
                with part("generator_step"):
                    loss = task.generator_losses(batch)[0]
            gen_opt.zero_grad()
            with part("generator_backward"):
                loss.backward()
        with part("optimizer"):
            gen_opt.step()

    def timed() -> dict:
        for _ in range(args.warmup):
            generator_cycle()
        sync()
        if device.type == "cuda":
            torch.cuda.reset_peak_memory_stats()
        t0 = time.perf_counter()
        for _ in range(args.steps):
            generator_cycle()
        sync()
        seconds = time.perf_counter() - t0
        out = {
            "seconds_per_generator_step": round(seconds / args.steps, 4),
            "training_samples_per_s": round(args.steps * batch_size / seconds, 2),
            "critic_batches_per_s": round(args.steps * n_critic / seconds, 3),
        }
        if device.type == "cuda":
            out["peak_memory_gib"] = round(torch.cuda.max_memory_allocated(device) / 2**30, 3)
        return out

    timings, variants = {}, {}
    bf16 = False
    for mode in args.modes:
        source = batches(mode, args, dict(dm.hparams), batch_size, height, width, device)
        timings[mode] = timed()
    for variant in args.variants:
        bf16, task.hparams.compile_backend = VARIANTS[variant]
        task.__dict__.pop("_compiled_networks", None)
        source = batches(args.modes[0], args, dict(dm.hparams), batch_size, height, width, device)
        variants[variant] = timed()
    profiled = None
    if not args.no_profile:
        bf16, task.hparams.compile_backend = False, None
        task.__dict__.pop("_compiled_networks", None)
        source = batches(args.modes[0], args, dict(dm.hparams), batch_size, height, width, device)
        profiled = profile_step(task, generator_cycle, timings[args.modes[0]]["seconds_per_generator_step"])
    result = {
        "benchmark": "train",
        "cpu_networks": args.cpu_networks,
        "config": str(args.config.relative_to(REPO) if args.config.is_relative_to(REPO) else args.config),
        "device": str(device) if device.type != "cuda" else torch.cuda.get_device_name(device),
        "environment": environment(),
        "raster": [height, width],
        "batch_size": batch_size,
        "n_critic": n_critic,
        "toggled": toggle,
        "variety_samples": task.hparams.variety_samples if task.hparams.variety_loss_weight > 0 else 0,
        "generator_steps_timed": args.steps,
        "data": str(args.data) if args.data else None,
        "num_workers": args.num_workers,
        "modes": timings,
        "variants": variants,
        "profile": profiled,
        **timings[args.modes[0]],
    }
    print(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
