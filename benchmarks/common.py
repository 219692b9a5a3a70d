"""What the benchmarks share: the zoo's CLI object, atomic text files, the environment record, the resumable
fit and evaluation through the task (``trainer.validate`` / ``trainer.test``).

A benchmark run is exactly ``python -m scgan_zoo fit <args>``: `make_cli` builds that CLI object without running
it, `fit_resumable` fits it so that a killed run continues from its last checkpoint, and `evaluate` scores a task
on one split with the task's own seeded evaluation (the metrics a benchmark adds with
`scgan_zoo.tasks.ForecastTask.add_evaluation_metrics` included).
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

import torch
import yaml

from scgan_zoo.io import atomic_path, atomic_write_bytes

REPO = Path(__file__).resolve().parents[1]


def write_text(path: Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically (`scgan_zoo.io`: temporary file + rename)."""
    atomic_write_bytes(path, text.encode())


def yaml_value(value: Any) -> str:
    """``value`` as a one-line YAML command-line value."""
    return yaml.safe_dump(value, default_flow_style=True).removesuffix("...\n").strip()


def environment(**extra: Any) -> dict[str, Any]:
    """The record of where a benchmark ran: Python, torch, CPU (architecture, processor, cores), torch's CPU
    threads, the 1-minute load average (other jobs slow a shared machine) and the GPU when there is one;
    ``extra`` adds the benchmark's own settings (e.g. ``accelerator``, ``device``)."""
    record: dict[str, Any] = {
        "python": platform.python_version(), "torch": torch.__version__, "machine": platform.machine(),
        "processor": platform.processor() or platform.machine(), "cpus": os.cpu_count(),
        "torch_threads": torch.get_num_threads(), "load_average_1min": round(os.getloadavg()[0], 2),
    }
    if torch.cuda.is_available():
        record["gpu"] = torch.cuda.get_device_name()
    return {**record, **extra}


def utc_now() -> str:
    """The current time, UTC, as the run records write it (``2026-12-18T09:30:00Z``)."""
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


def data_counts(root: Path) -> dict[str, dict[str, int]]:
    """Scenes and samples per split of the dataset at ``root`` (its manifest)."""
    from scgan_zoo.data.manifest import read_manifest

    splits = read_manifest(root)["splits"]
    return {k: {"scenes": int(v.get("scenes", 0)), "samples": int(v["samples"])} for k, v in splits.items()}


def copy_training_log(work: Path, dest: Path) -> int:
    """Concatenate the CSV logs of a run's fit (one version per start or resume) into ``dest``; returns rows."""
    rows: list[dict[str, str]] = []
    for f in sorted((work / "logs").glob("version_*/metrics.csv"), key=lambda p: int(p.parent.name.split("_")[1])):
        with open(f, newline="") as fh:
            rows += list(csv.DictReader(fh))
    if not rows:
        return 0
    fields = list(dict.fromkeys(k for r in rows for k in r))
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=fields, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    write_text(dest, buf.getvalue())
    return len(rows)


def make_cli(args: list[str], threads: int | None = None) -> Any:
    """The CLI object of ``python -m scgan_zoo fit <args>`` (not run); ``threads``: torch CPU threads to set."""
    from scgan_zoo.cli import cli_main

    if threads is not None:
        torch.set_num_threads(threads)
    argv, sys.argv = sys.argv, sys.argv[:1]  # the CLI parses `args` only, not the benchmark's own arguments
    try:
        return cli_main(args, run=False)
    finally:
        sys.argv = argv


def final_checkpoint(work: Path, args: list[str]) -> Path:
    """Where the run of these CLI arguments leaves its final checkpoint (named by their digest)."""
    return work / f"final-{hashlib.sha1(json.dumps(args).encode()).hexdigest()[:12]}.ckpt"


def fit_resumable(cli: Any, args: list[str], work: Path, label: str) -> float:
    """``cli.trainer.fit`` resuming from ``work/last.ckpt`` and ending with `final_checkpoint`; returns seconds.

    ``work/args.json`` stamps the arguments a run's checkpoints belong to: a ``last.ckpt`` of other
    arguments, or without a stamp (it cannot be checked), is refused rather than resumed as this run.
    """
    last, stamp = work / "last.ckpt", work / "args.json"
    if last.is_file() and (not stamp.is_file() or json.loads(stamp.read_text()) != args):
        why = "has no args.json to check it against" if not stamp.is_file() else "is of a run with other arguments"
        raise SystemExit(f"{last} {why}; delete {work} (or use another --name / --work-dir)")
    write_text(stamp, json.dumps(args) + "\n")
    resume = str(last) if last.is_file() else None
    print(f"[{label}] fit{' (resumed)' if resume else ''}: {' '.join(args)}", file=sys.stderr)
    t0 = time.perf_counter()
    cli.trainer.fit(cli.model, datamodule=cli.datamodule, ckpt_path=resume)
    seconds = time.perf_counter() - t0
    with atomic_path(final_checkpoint(work, args)) as tmp:
        cli.trainer.save_checkpoint(tmp)
    return seconds


def evaluation_trainer() -> Any:
    """A one-process CPU ``Trainer`` for ``validate`` / ``test`` over every batch, writing nothing (no logger,
    checkpoints, progress bar or model summary)."""
    from lightning.pytorch import Trainer

    return Trainer(accelerator="cpu", devices=1, logger=False, enable_checkpointing=False, enable_progress_bar=False,
                   enable_model_summary=False, limit_val_batches=1.0, limit_test_batches=1.0)


SCENE_METRICS = ("paper_by_scene", "oracle_by_scene")
"""The names `add_scene_metrics` gives its `scgan_zoo.metrics.ByScene` metrics among a task's added metrics."""


def add_scene_metrics(task: Any) -> None:
    """Score the paper's columns and the oracle's per test scene in ``task``'s evaluation (`SCENE_METRICS`:
    `ByScene` over `paper_metrics()`, and over `oracle_metrics()` on the batches that carry the oracle);
    a no-op when they are there already."""
    from scgan_zoo.metrics import ByScene, oracle_metrics, paper_metrics

    if SCENE_METRICS[0] in task.added_metrics["test"]:
        return
    task.add_evaluation_metrics({
        SCENE_METRICS[0]: ByScene(paper_metrics()),
        SCENE_METRICS[1]: ByScene(oracle_metrics(), requires=("oracle_futures", "oracle_weights")),
    })


def merge_scene_records(*parts: dict[str, Any]) -> dict[str, Any]:
    """One ``{scene: {"actors", "sums", "counts"}}`` record from `ByScene` results over the same scenes (the
    columns of each part side by side; a scene only some parts have keeps what those have)."""
    out: dict[str, Any] = {}
    for part in parts:
        for scene, rec in part.items():
            entry = out.setdefault(scene, {"actors": rec["actors"], "sums": {}, "counts": {}})
            entry["sums"].update(rec["sums"])
            entry["counts"].update(rec["counts"])
    return dict(sorted(out.items()))


def evaluate(task: Any, datamodule: Any, split: str, trainer: Any = None, per_scene: bool = False) -> dict[str, Any]:
    """``task``'s evaluation of ``split`` (``"val"``: ``trainer.validate``, ``"test"``: ``trainer.test``) over
    every batch, with the task's fixed evaluation seeds.

    Returns the logged metrics without the ``<split>/`` prefix, then the results of the metrics added with
    ``task.add_evaluation_metrics`` (their computed values, dicts included; they replace a logged copy of the
    same name). ``trainer``: the run's own (its batch limits are lifted: a fit may run without validation),
    default `evaluation_trainer`. ``per_scene``: also ``"per_scene"``, the columns' sums and counts per scene
    of the split (`add_scene_metrics`, `merge_scene_records`), from which a column's value on any set of the
    scenes is recomputed (`scgan_zoo.metrics.scenes.pooled_value`).
    """
    if per_scene:
        add_scene_metrics(task)
    trainer = trainer or evaluation_trainer()
    trainer.limit_val_batches = trainer.limit_test_batches = 1.0
    run = trainer.validate if split == "val" else trainer.test
    (logged,) = run(task, datamodule=datamodule, verbose=False)
    results = {k.removeprefix(f"{split}/"): float(v) for k, v in sorted(logged.items())}
    added = dict(task.evaluation_results.get(split, {}))
    scenes = merge_scene_records(*(added.pop(name) for name in SCENE_METRICS if name in added))
    return {**results, **added, **({"per_scene": scenes} if per_scene else {})}
