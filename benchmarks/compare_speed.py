"""Training throughput of this checkout against a base revision: both checkouts' own ``bench_train``, interleaved.

    python -m benchmarks.compare_speed --base main --threads 2 --out benchmarks/results/speed/compare.json

The base revision is checked out into a temporary git worktree (removed at the end). For each round, each
configuration and each checkout (the order alternating between rounds: A B, B A, ...) the checkout's own
``python -m benchmarks.bench_train`` runs in a fresh process with that checkout first on ``PYTHONPATH`` and
``OMP_NUM_THREADS``/``MKL_NUM_THREADS`` = ``--threads``, on one synthetic batch reused (``--modes random``,
the optimisation cost alone). Configurations:

* ``quickstart``: the checkout's ``configs/quickstart.yaml`` (batch 32, 64 x 64);
* ``cpu_networks``: ``configs/models/scgan.yaml`` with `paper_tables.CPU_NETWORKS` and the tables' 64 x 64
  raster at 1 m/px, batch 32, written to one YAML file that both checkouts read (a base ``bench_train`` without
  ``--cpu-networks`` reads it through ``--config``).

``ratio_samples_per_s`` is the head's median training samples/s over the base's. After the timing, one
generator step of each checkout and configuration runs under the torch profiler (``profile``): the harness
(`profile_child`, in this file, run with the checkout's ``PYTHONPATH``) wraps that checkout's own
``bench_train`` timed loop (its first ``time.perf_counter`` call starts the profiler, the second stops it) and
labels parts every revision has (the rest of the step is ``other``): ``generator`` and ``critic`` (their modules' calls; a critic's ``condition`` and
``score`` too), ``gradient_penalty`` (``torch.autograd.grad``: the penalty's input gradient) and ``optimizer``;
each part's ``.backward`` is its autograd nodes' time (`benchmarks.profile_parts`; the gradient penalty's is its
double backward). The JSON also holds the operations with the most self time. Writes atomically; prints the
summary.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve()
CONFIGS = ("quickstart", "cpu_networks")


def _repo() -> Path:
    return HERE.parents[1]


def git(*args: str, cwd: Path | None = None) -> str:
    return subprocess.run(["git", *args], cwd=cwd or _repo(), check=True, capture_output=True, text=True).stdout.strip()


def cpu_networks_config(repo: Path, path: Path) -> Path:
    """``configs/models/scgan.yaml`` of ``repo`` with the tables' CPU networks and raster, written to ``path``."""
    import yaml

    from benchmarks.bench_train import CPU_RASTER
    from benchmarks.paper_tables import CPU_NETWORKS

    cfg = yaml.safe_load((repo / "configs" / "models" / "scgan.yaml").read_text())
    cfg["model"]["init_args"]["model"]["init_args"].update({**CPU_NETWORKS["SCGAN"], **CPU_RASTER})
    path.write_text(yaml.safe_dump(cfg, sort_keys=False))
    return path


def last_json(stdout: str, what: str) -> dict[str, Any]:
    """The JSON object a benchmark printed last (``json.dumps(indent=2)``: it opens with a line ``{``)."""
    start = stdout.rfind("\n{\n")
    start = 0 if stdout.startswith("{\n") and start < 0 else start
    if start < 0:
        raise RuntimeError(f"{what}: no JSON object in its output:\n{stdout[-2000:]}")
    return json.loads(stdout[start:])


def run_checkout(checkout: Path, args: list[str], threads: int, what: str, script: list[str] | None = None,
                 timeout: float = 900) -> dict[str, Any]:
    """Run ``python -m benchmarks.bench_train args`` (or ``script``) in ``checkout`` with its package first."""
    env = {**os.environ, "PYTHONPATH": str(checkout), "OMP_NUM_THREADS": str(threads), "MKL_NUM_THREADS": str(threads)}
    cmd = [sys.executable, *(script or ["-m", "benchmarks.bench_train"]), *args]
    proc = subprocess.run(cmd, cwd=checkout, env=env, capture_output=True, text=True, timeout=timeout)
    if proc.returncode != 0:
        raise RuntimeError(f"{what}: {' '.join(cmd)} failed ({proc.returncode}):\n{proc.stderr[-3000:]}")
    return last_json(proc.stdout, what)


def bench_args(name: str, checkout: Path, cpu_config: Path, steps: int, warmup: int,
               like_base: bool = True) -> list[str]:
    config = checkout / "configs" / "quickstart.yaml" if name == "quickstart" else cpu_config
    args = ["--config", str(config), "--steps", str(steps), "--warmup", str(warmup), "--modes", "random",
            "--variants", "fp32", "--batch-size", "32"]
    source = (checkout / "benchmarks" / "bench_train.py").read_text()
    if "--no-profile" in source:
        args.append("--no-profile")  # timing only; the profile below is the same harness for both
    if like_base and "--no-toggle" in source:
        # Older harnesses also computed the frozen network's weight gradients; time the same work on both sides.
        args.append("--no-toggle")
    return args


# ------------------------------------------------------------------------------------------------ profile child
def _load_profile_parts() -> Any:
    """`benchmarks.profile_parts` of *this* file's checkout (the child's ``benchmarks`` package is the other's)."""
    spec = importlib.util.spec_from_file_location("_compare_profile_parts", HERE.parent / "profile_parts.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def profile_child(bench_argv: list[str]) -> dict[str, Any]:
    """Profile one timed generator step of the ``bench_train`` on ``PYTHONPATH`` (see the module docstring)."""
    import torch
    from torch.optim.optimizer import register_optimizer_step_post_hook, register_optimizer_step_pre_hook
    from torch.profiler import ProfilerActivity, profile

    import benchmarks.bench_train as bench
    from scgan_zoo.models import critics, generator

    pp = _load_profile_parts()
    open_parts: list[Any] = []

    def enter(label: str) -> None:
        cm = pp.part(label)
        cm.__enter__()
        open_parts.append(cm)

    def leave() -> None:
        open_parts.pop().__exit__(None, None, None)

    def labelled(fn: Any, label: str) -> Any:
        def call(*a: Any, **k: Any) -> Any:
            with pp.part(label):
                return fn(*a, **k)
        return call

    critic_classes = tuple(c for c in vars(critics).values()  # the critics themselves, not the encoders they import
                           if isinstance(c, type) and issubclass(c, torch.nn.Module) and c.__module__ == critics.__name__)

    def pre(module: Any, _inputs: Any) -> None:
        if isinstance(module, generator.TrajectoryGenerator):
            enter("generator")
        elif isinstance(module, critic_classes):
            enter("critic")

    def post(module: Any, _inputs: Any, _out: Any) -> None:
        if isinstance(module, (generator.TrajectoryGenerator, *critic_classes)):
            leave()

    hooks = [torch.nn.modules.module.register_module_forward_pre_hook(pre),
             torch.nn.modules.module.register_module_forward_hook(post),
             register_optimizer_step_pre_hook(lambda *a: enter("optimizer")),
             register_optimizer_step_post_hook(lambda *a: leave())]
    for cls in critic_classes:
        for name in ("condition", "score"):
            if name in vars(cls):
                setattr(cls, name, labelled(vars(cls)[name], "critic"))
    torch.autograd.grad = labelled(torch.autograd.grad, "gradient_penalty")

    state: dict[str, Any] = {"calls": 0, "prof": None}
    real_time = time

    class Clock:
        """``time`` for the benchmark: its first ``perf_counter`` starts the profiler, the second stops it."""

        def __getattr__(self, name: str) -> Any:
            return getattr(real_time, name)

        def perf_counter(self) -> float:
            state["calls"] += 1
            if state["calls"] == 1:
                state["prof"] = profile(activities=[ProfilerActivity.CPU], with_flops=True)
                state["prof"].__enter__()
                enter("other")  # the step's time outside the labelled parts (data, losses, zero_grad)
            elif state["calls"] == 2:
                leave()
                state["prof"].__exit__(None, None, None)
            return real_time.perf_counter()

    bench.time = Clock()
    if hasattr(bench, "part"):  # a bench_train with its own part labels: the same coarse parts for every revision
        bench.part = lambda name: contextlib.nullcontext()
    with contextlib.redirect_stdout(sys.stderr):
        bench.main(bench_argv)
    for h in hooks:
        h.remove()
    prof = state["prof"]
    events = prof.events()
    ms = pp.attribute(events)
    return {"ms_per_generator_step": ms, "shares": pp.shares(ms), "counted_gflop": round(pp.flops(events) / 1e9, 4),
            "top_ops_self_ms": pp.top_ops(prof.key_averages())}


# ------------------------------------------------------------------------------------------------------- main
def compare(base_dir: Path, head_dir: Path, opts: argparse.Namespace, tmp: Path) -> dict[str, Any]:
    # From the base's scgan.yaml: a later revision reads it too (its new options have defaults), an older one
    # would refuse the head's file if that spells options the base does not have.
    cpu_config = cpu_networks_config(base_dir, tmp / "cpu_networks.yaml")
    checkouts = {"base": base_dir, "head": head_dir}
    runs: dict[str, dict[str, list[dict[str, float]]]] = {c: {k: [] for k in checkouts} for c in opts.configs}
    for r in range(opts.rounds):
        order = list(checkouts) if r % 2 == 0 else list(reversed(checkouts))
        for name in opts.configs:
            for which in order:
                d = checkouts[which]
                out = run_checkout(d, bench_args(name, d, cpu_config, opts.steps, opts.warmup, opts.like_base), opts.threads,
                                   f"{which} {name} round {r}")
                runs[name][which].append({k: out[k] for k in ("seconds_per_generator_step", "training_samples_per_s")})
                print(f"round {r} {name:12s} {which}: {out['training_samples_per_s']} samples/s", file=sys.stderr)
    result: dict[str, Any] = {}
    for name in opts.configs:
        entry: dict[str, Any] = {}
        for which in checkouts:
            sps = [x["training_samples_per_s"] for x in runs[name][which]]
            entry[which] = {"runs": runs[name][which], "median_samples_per_s": statistics.median(sps)}
        entry["ratio_samples_per_s"] = round(entry["head"]["median_samples_per_s"] / entry["base"]["median_samples_per_s"], 3)
        if opts.profile:
            entry["profile"] = {
                which: run_checkout(d, ["--profile-child", *bench_args(name, d, cpu_config, 1, opts.warmup, opts.like_base)],
                                    opts.threads, f"{which} {name} profile", script=[str(HERE)])
                for which, d in checkouts.items()
            }
        result[name] = entry
    return result


def main(argv: list[str] | None = None) -> dict[str, Any]:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--profile-child"]:
        out = profile_child(argv[1:])
        print(json.dumps(out, indent=2))
        return out
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--base", required=True, help="the base git revision (e.g. main, a commit)")
    p.add_argument("--threads", type=int, default=2, help="intra-op threads of every run (OMP/MKL)")
    p.add_argument("--rounds", type=int, default=3, help="interleaved rounds (each: every config, both checkouts)")
    p.add_argument("--steps", type=int, default=8, help="timed generator steps per run")
    p.add_argument("--warmup", type=int, default=1)
    p.add_argument("--configs", nargs="+", default=list(CONFIGS), choices=CONFIGS)
    p.add_argument("--task-harness", dest="like_base", action="store_false",
                   help="time each checkout's harness as it is (a head bench_train freezes the other network as the "
                        "task does; an older one did not): by default a harness that can (--no-toggle) does the "
                        "base's work, so the ratio is the step's speed-up alone")
    p.add_argument("--no-profile", dest="profile", action="store_false", help="skip the profiles")
    p.add_argument("--out", type=Path, default=None, help="write the JSON here too (atomically)")
    opts = p.parse_args(argv)
    from benchmarks.common import environment, write_text

    repo = _repo()
    base_commit = git("rev-parse", opts.base)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="compare_speed_") as tmp:
        base_dir = Path(tmp) / "base"
        git("worktree", "add", "--detach", str(base_dir), base_commit)
        try:
            configs = compare(base_dir, repo, opts, Path(tmp))
        finally:
            git("worktree", "remove", "--force", str(base_dir))
    result = {
        "benchmark": "compare_speed",
        "base": {"rev": opts.base, "commit": base_commit},
        "head": {"commit": git("rev-parse", "HEAD"), "uncommitted_changes": bool(git("status", "--porcelain"))},
        "like_base_harness": opts.like_base, "threads": opts.threads, "rounds": opts.rounds, "steps": opts.steps, "warmup": opts.warmup,
        "environment": environment(),
        "configs": configs,
        "seconds": round(time.perf_counter() - t0, 1),
    }
    text = json.dumps(result, indent=2)
    if opts.out:
        opts.out.parent.mkdir(parents=True, exist_ok=True)
        write_text(opts.out, text + "\n")
    print(text)
    return result


if __name__ == "__main__":
    main()
