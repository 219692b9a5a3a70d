"""Pretrain on the synthetic world, fine-tune on real roads (issue 27, item 3): the Argoverse 2 sample's three
scenarios rotated through train / val / test, four predictors per fold on its test scenario.

    nice python -m benchmarks.transfer --part 0/2 --data-dir D --work-dir W &    # two processes, one thread each
    nice python -m benchmarks.transfer --part 1/2 --data-dir D --work-dir W &
    python -m benchmarks.transfer --report-only                                 # the tables from the run records

Steps (public zoo APIs only):

1. Per fold, ``data av2 --split list --split_scenarios {train: [A], val: [B], test: [C]}`` at the synthetic
   checkpoints' geometry (64 x 64 rasters at 1 m/px, origin (10, 32); a 150 x 100 field at 1 m; the paper's time
   layout) with every moving vehicle at every step (`write_av2_dataset`). Fold ``k`` trains on scenario ``k``,
   validates on ``k + 1`` and tests on ``k + 2`` (mod 3) of `SCENARIOS` (their hash order, so fold 0 is
   ``--split hash``'s split).
2. Per fold, the predictors (`PREDICTORS`): the zoo's ``constant_velocity``; the synthetic checkpoints alone
   (``--model.init_args.init_from scgan.l2_synthetic_2000steps`` / ``scgan.synthetic_2000steps``, not trained);
   SC-GAN-l2 trained from scratch on the fold's train scenario with the synthetic checkpoint's config (the CPU
   networks, Adam 5e-4, betas (0.5, 0.9), batch 32; ``--steps`` generator steps); and fine-tuned from
   ``scgan.l2_synthetic_2000steps`` (``--model.init_args.init_from``, the same steps) at each learning rate of
   ``--finetune-lrs``, the one with the best validation ``--select-metric`` being the fold's ``finetune`` row.
   Every fit validates every ``--val-every`` generator steps on the fold's val scenario and keeps its best
   checkpoint on ``--select-metric`` (``ModelCheckpoint``); that checkpoint is what is tested.
3. Each predictor is evaluated on the fold's val and test scenarios by ``trainer.validate`` / ``trainer.test``
   with the Argoverse 2 benchmark's metrics added (`benchmarks.av2_benchmark.add_metrics`: 20 samples per actor
   with the zoo's evaluation seeds, 6 weighted modes by `LeaderboardFromSamples`, ORD / ORFP of 3 samples) and
   the paper's columns; ORFP also per speed class of the target (`SpeedClassOffRoad`).

Outputs under ``--out`` (default ``benchmarks/results/transfer/``): ``runs/fold<k>.<predictor>.json`` per run (its
commands, data counts, seed, steps, learning rate, fit seconds, best checkpoint, validation curve in
``runs/fold<k>.<predictor>.metrics.csv``, val and test metrics), ``results.json`` (every fold and the mean over
folds) and ``table.md``. A run whose record exists with the same arguments is skipped; a fit resumes from its
last checkpoint (`benchmarks.common.fit_resumable`); ``--part i/n`` runs every n-th job only.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import torch
from torch import Tensor
from torchmetrics import Metric

from benchmarks.common import (
    REPO,
    copy_training_log,
    data_counts,
    environment,
    evaluate,
    fit_resumable,
    make_cli,
    utc_now,
    write_text,
    yaml_value,
)
from benchmarks.paper_tables import CPU_NETWORKS, MODEL_PREFIX
from benchmarks.world_gap import DEFAULT_AV2, GEOMETRY

SCENARIOS = ("0a1e6f0a", "7fab2350", "adcf7d18")
"""The shared sample's scenarios (id prefixes) in the order of ``--split hash`` (train, val, test of fold 0)."""
PRETRAINED = "scgan.l2_synthetic_2000steps"
"""The synthetic checkpoint the fine-tuning starts from by default (``--pretrained``; SC-GAN-l2 at the CPU size)."""
ZOO_PREDICTORS = {"constant_velocity": None, "zoo_scgan_l2": PRETRAINED, "zoo_scgan": "scgan.synthetic_2000steps"}
"""Untrained rows: the zoo's constant velocity and the synthetic checkpoints alone (``zoo_scgan_l2``: the one
fine-tuning starts from, `zoo_predictors`)."""


def zoo_predictors(pretrained: str = PRETRAINED) -> dict[str, str | None]:
    """`ZOO_PREDICTORS` with ``zoo_scgan_l2`` the checkpoint the fine-tuning starts from."""
    return {**ZOO_PREDICTORS, "zoo_scgan_l2": pretrained}
SLOW = 2.0  # m/s at t_c: world_gap's slow targets
MODEL_CONFIG = "configs/models/scgan_l2.yaml"
CV_CONFIG = "configs/models/constant_velocity.yaml"
DATA_CONFIG = "configs/data/av2.yaml"
PAPER_COLUMNS = [("l2_mean3_avg", "l2 mean@3 avg (m)"), ("l2_min3_avg", "l2 min@3 avg (m)"),
                 ("l2_min20_avg", "l2 min@20 avg (m)"), ("ord_mean3_avg", "ORD mean@3 avg (m)"),
                 ("orfp_mean3_avg", "ORFP mean@3 avg (%)")]
BOARD_COLUMNS = [("min_ade_6", "min@6 ADE (m)"), ("min_fde_6", "min@6 FDE (m)"), ("miss_rate_6", "MR@6"),
                 ("brier_min_fde_6", "brier-minFDE@6 (m)")]
SPEED_COLUMNS = [("orfp_slow", "ORFP slow (%)"), ("orfp_moving", "ORFP moving (%)")]


def folds(scenarios: tuple[str, ...] = SCENARIOS) -> list[dict[str, list[str]]]:
    """The rotation: fold ``k`` trains on ``scenarios[k]``, validates on ``[k + 1]`` and tests on ``[k + 2]``
    (indices mod their number): each scenario is once in each role."""
    n = len(scenarios)
    if n < 3 or len(set(scenarios)) != n:
        raise ValueError(f"folds need at least 3 distinct scenarios, got {list(scenarios)}")
    return [{"train": [scenarios[k]], "val": [scenarios[(k + 1) % n]], "test": [scenarios[(k + 2) % n]]}
            for k in range(n)]


def convert_fold(root: Path, out: Path, split_scenarios: dict[str, list[str]], time_stride: int = 1) -> Path:
    """The fold's dataset at ``out`` (``data av2 --split list``; `write_av2_dataset` resumes an unfinished one)."""
    from scgan_zoo.data.build import Av2DatasetConfig, write_av2_dataset

    if not (out / "manifest.json").is_file():
        print(f"converting {split_scenarios} -> {out}", file=sys.stderr)
        write_av2_dataset(root, out, Av2DatasetConfig(split="list", split_scenarios=split_scenarios, scenes_per_shard=1,
                                                      time_stride=time_stride, **GEOMETRY))
    return out


def convert_command(root: Path, out: Path, split_scenarios: dict[str, list[str]], time_stride: int) -> str:
    """The ``python -m scgan_zoo data av2`` command `convert_fold` runs in process."""
    geo = [f"--{k} {json.dumps(list(v)) if isinstance(v, tuple) else v}" for k, v in GEOMETRY.items()]
    return (f"python -m scgan_zoo data av2 --root {root} --out {out} --split list --split_scenarios "
            f"'{yaml_value(split_scenarios)}' --scenes_per_shard 1 --time_stride {time_stride} " + " ".join(geo))


# ---------------------------------------------------------------------------------------------- the jobs
def jobs(opts: argparse.Namespace) -> list[tuple[int, str]]:
    """Every ``(fold, predictor)`` of the benchmark: the untrained rows of every fold, then per fold scratch and
    fine-tuning at the first of ``--finetune-lrs``, then the other rates fold by fold (so that a budget cut short
    leaves whole folds of the first pair; with ``--part`` the pair runs side by side)."""
    untrained = [(k, name) for k in opts.folds for name in zoo_predictors(opts.pretrained)]
    first = [(k, name) for k in opts.folds for name in ("scratch", finetune_name(opts.finetune_lrs[0]))]
    rest = [(k, finetune_name(lr)) for lr in opts.finetune_lrs[1:] for k in opts.folds]
    return untrained + first + rest


def finetune_name(lr: float) -> str:
    return f"finetune_lr{lr:g}"


def common_args(opts: argparse.Namespace, data_root: Path, work: Path, model_config: str = MODEL_CONFIG) -> list[str]:
    """The CLI arguments every fit and evaluation shares: ``model_config`` and the Argoverse 2 data config, seed,
    one CPU device, the fold's data."""
    return ["--config", model_config, "--config", DATA_CONFIG, "--seed_everything", str(opts.seed),
            "--trainer.accelerator", "cpu", "--trainer.devices", "1", "--trainer.strategy", "auto",
            "--trainer.enable_progress_bar", "false", "--trainer.enable_model_summary", "false",
            "--trainer.default_root_dir", str(work), "--data.root", str(data_root), "--data.num_workers", "0",
            "--data.batch_size", str(opts.batch_size), "--data.shuffle_buffer", "500", "--data.seed", str(opts.seed)]


def fit_args(opts: argparse.Namespace, data_root: Path, work: Path, lr: float, init_from: str | None) -> list[str]:
    """``python -m scgan_zoo fit`` of one trained row: the synthetic checkpoint's config (or, with ``init_from``,
    its model section and weights), ``--steps`` generator steps, validation every ``--val-every`` and the best
    validation checkpoint kept as ``work/best.ckpt``."""
    best = {"class_path": "lightning.pytorch.callbacks.ModelCheckpoint",
            "init_args": {"dirpath": str(work), "filename": "best", "monitor": f"val/{opts.select_metric}", "mode": "min",
                          "save_top_k": 1, "save_last": False, "auto_insert_metric_name": False,
                          # explicit: the list is merged into the model config's, whose first callback saves by steps
                          "every_n_train_steps": 0, "every_n_epochs": 1}}
    last = {"class_path": "lightning.pytorch.callbacks.ModelCheckpoint",
            "init_args": {"dirpath": str(work), "save_last": True, "save_top_k": 0, "every_n_train_steps": opts.val_every}}
    logger = {"class_path": "lightning.pytorch.loggers.CSVLogger", "init_args": {"save_dir": str(work), "name": "logs"}}
    n_critic = 3  # the config's: val_check_interval counts training batches
    args = [*common_args(opts, data_root, work), "--data.in_memory", "true",
            "--trainer.max_steps", str(opts.steps), "--trainer.callbacks", yaml_value([best, last]),
            "--trainer.logger", yaml_value(logger), "--trainer.log_every_n_steps", "30",
            "--trainer.limit_val_batches", "1.0", "--trainer.num_sanity_val_steps", "0",
            "--trainer.check_val_every_n_epoch", "null", "--trainer.val_check_interval", str(opts.val_every * n_critic),
            "--model.init_args.leaderboard", "true"]
    if init_from is None:  # the synthetic checkpoint's architecture (the command of its run)
        h, w, res, origin = (GEOMETRY[k] for k in ("raster_height", "raster_width", "raster_resolution", "raster_origin"))
        for k, v in {**CPU_NETWORKS["SCGAN"], "height": h, "width": w, "resolution": res, "origin": list(origin)}.items():
            args += [MODEL_PREFIX + k, yaml_value(v)]
    else:
        args += ["--model.init_args.init_from", init_from]
    for opt in ("generator_optimizer", "critic_optimizer"):
        args += [f"--model.init_args.{opt}.init_args.lr", str(lr),
                 f"--model.init_args.{opt}.init_args.betas", yaml_value(list(opts.betas))]
    return args


def eval_args(opts: argparse.Namespace, data_root: Path, work: Path, init_from: str | None) -> list[str]:
    """The CLI of an evaluated predictor: constant velocity (``init_from`` None) or SC-GAN-l2's config with the
    weights (and model section) of ``init_from``, a zoo name or a checkpoint file."""
    if init_from is None:
        return common_args(opts, data_root, work, CV_CONFIG) + ["--trainer.logger", "false", "--trainer.callbacks", "[]"]
    return common_args(opts, data_root, work) + ["--trainer.logger", "false", "--trainer.callbacks", "[]",
                                                 "--model.init_args.init_from", init_from]


class SpeedClassOffRoad(Metric):
    """ORFP mean@3 avg (%, the task's ``orfp_mean3_avg``: `OffRoadFalsePositive` of the first ``num_samples``
    samples) split by the target's speed at t_c, below / at least ``slow`` m/s: ``update(preds [B, K, T, 2],
    batch)``; ``compute()`` gives ``{"orfp_slow", "orfp_moving", "slow_targets", "moving_targets"}`` (an ORFP
    is None where its class has no pair)."""

    full_state_update = False

    def __init__(self, slow: float = SLOW, num_samples: int = 3, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.slow, self.num_samples = slow, num_samples
        for name in ("off", "pairs", "targets"):
            self.add_state(name, default=torch.zeros(2, dtype=torch.int64), dist_reduce_fx="sum")

    def update(self, preds: Tensor, batch: Any) -> None:
        from scgan_zoo.geometry import V
        from scgan_zoo.metrics import OffRoadFalsePositive

        (future, valid), kwargs = OffRoadFalsePositive("avg").batch_inputs(batch)
        slow = batch.history[:, -1, V] < self.slow
        for c, keep in enumerate((slow, ~slow)):  # the other class's regions count as empty: skipped
            part = OffRoadFalsePositive("avg").to(preds.device)
            wkb = [w if k else b"" for w, k in zip(kwargs["drivable_wkb"], keep.tolist(), strict=True)]
            dist = kwargs["drivable_dist"]
            dist = torch.where(keep.to(dist.device)[:, None, None], dist, torch.full_like(dist, math.inf))
            part.update(preds[:, : self.num_samples], future, valid, **{**kwargs, "drivable_wkb": wkb, "drivable_dist": dist})
            self.off[c] += part.off.to(self.off)
            self.pairs[c] += part.pairs.to(self.pairs)
            self.targets[c] += int(keep.sum())

    def compute(self) -> dict[str, Any]:
        orfp = [float(100 * self.off[c] / self.pairs[c]) if self.pairs[c] > 0 else None for c in (0, 1)]
        return {"orfp_slow": orfp[0], "orfp_moving": orfp[1], "slow_targets": int(self.targets[0]),
                "moving_targets": int(self.targets[1])}


def add_all_metrics(task: Any) -> None:
    """The benchmark's metrics on ``task``: the Argoverse 2 benchmark's (`benchmarks.av2_benchmark.add_metrics`:
    the leaderboard's from 20 samples -> 6 modes, ORD / ORFP) and ORFP per speed class (`SpeedClassOffRoad`)."""
    from benchmarks.av2_benchmark import add_metrics

    add_metrics(task)
    task.add_evaluation_metrics({"speed_class": SpeedClassOffRoad()})


def score(task: Any, dm: Any, split: str) -> dict[str, Any]:
    """``task`` (with `add_all_metrics`) on ``split``: the paper's columns and the added metrics, flat."""
    r = evaluate(task, dm, split)
    return {**{k: v for k, v in r.items() if isinstance(v, float)}, **r["board"], **r["offroad"], **r["speed_class"],
            "drivable_status": r["drivable_status"]}


def run_job(fold: int, name: str, opts: argparse.Namespace) -> dict[str, Any]:
    """One row of one fold (see the module docstring): its record, written to ``runs/fold<k>.<name>.json``."""
    split_scenarios = folds()[fold]
    data_root = convert_fold(opts.av2_root, opts.data_dir / f"fold{fold}", split_scenarios, opts.time_stride)
    tag = f"fold{fold}.{name}"
    work = opts.work_dir / tag
    path = opts.out / "runs" / f"{tag}.json"
    zoo = zoo_predictors(opts.pretrained)
    trained = name not in zoo
    lr = opts.lr if name == "scratch" else (float(name.removeprefix("finetune_lr")) if trained else None)
    args = fit_args(opts, data_root, work, lr, None if name == "scratch" else opts.pretrained) if trained else None
    if path.is_file():
        old = json.loads(path.read_text())
        if old.get("fit_args") == args and old.get("steps") == (opts.steps if trained else None):
            return old
        raise SystemExit(f"{path}: exists from a run with other arguments; delete it or use another --out")
    fit_s, curve, best = 0.0, None, None
    if trained:
        cli = make_cli(args, opts.threads)
        done = work / "done.json"
        if not done.is_file():
            fit_s = fit_resumable(cli, args, work, tag)
            cb = next(c for c in cli.trainer.checkpoint_callbacks if c.monitor)
            write_text(done, json.dumps({"fit_seconds": fit_s, "best_model_path": cb.best_model_path,
                                         "best_model_score": float(cb.best_model_score)}) + "\n")
        info = json.loads(done.read_text())
        fit_s, best = info["fit_seconds"], info["best_model_path"]
        rows = copy_training_log(work, path.with_suffix(".metrics.csv"))
        curve = validation_curve(path.with_suffix(".metrics.csv"), opts.select_metric) if rows else []
    source = best if trained else zoo[name]
    ev = eval_args(opts, data_root, work / "eval", source)
    t0 = time.perf_counter()
    cli = make_cli(ev, opts.threads)
    add_all_metrics(cli.model)
    metrics = {split: score(cli.model, cli.datamodule, split) for split in ("val", "test")}
    eval_s = time.perf_counter() - t0
    record = {
        "fold": fold, "predictor": name, "splits": split_scenarios, "seed": opts.seed,
        "steps": opts.steps if trained else None, "learning_rate": lr, "betas": list(opts.betas) if trained else None,
        "init_from": (opts.pretrained if name != "scratch" else None) if trained else zoo[name],
        "select_metric": opts.select_metric if trained else None,
        "commands": {"data": convert_command(opts.av2_root, data_root, split_scenarios, opts.time_stride),
                     **({"fit": "python -m scgan_zoo fit " + " ".join(args)} if trained else {}),
                     "evaluate": "python -m scgan_zoo test " + " ".join(ev)},
        "fit_args": args, "fit_seconds": round(fit_s, 1), "eval_seconds": round(eval_s, 1),
        "best_checkpoint": best, "validation_curve": curve,
        "data_counts": data_counts(data_root),
        "val_metrics": metrics["val"], "metrics": metrics["test"],
        "environment": environment(evaluation_device="cpu"), "finished_utc": utc_now(),
    }
    write_text(path, json.dumps(record, indent=2) + "\n")
    return record


def validation_curve(csv_path: Path, metric: str, n_critic: int = 3) -> list[dict[str, float]]:
    """``[{generator_steps, <metric>, min_ade_6, min_fde_6, orfp_mean3_avg}]`` per validation of a fit, from its CSV
    log (whose ``step`` counts training batches: ``n_critic`` per generator step, the config's)."""
    import csv

    keep = (metric, "min_ade_6", "min_fde_6", "orfp_mean3_avg")
    out = []
    with open(csv_path, newline="") as fh:
        for row in csv.DictReader(fh):
            if row.get(f"val/{metric}"):
                out.append({"generator_steps": (int(float(row["step"])) + 1) // n_critic,
                            **{k: float(row[f"val/{k}"]) for k in keep if row.get(f"val/{k}")}})
    return out


# ---------------------------------------------------------------------------------------------- the table
def collect(records: list[dict[str, Any]], finetune_lrs: list[float], select_metric: str) -> dict[str, Any]:
    """Per fold the rows (the untrained ones, ``scratch`` and ``finetune``: the fine-tuning learning rate with the
    lowest validation ``select_metric``, its runs listed under ``finetune_trials``) and their mean over the
    folds that have every row; a missing row is left out, never filled in."""
    by_fold: dict[int, dict[str, dict[str, Any]]] = {}
    for r in records:
        by_fold.setdefault(r["fold"], {})[r["predictor"]] = r
    out: dict[str, Any] = {"folds": {}, "mean": {}, "select_metric": select_metric}
    for fold in sorted(by_fold):
        rows = by_fold[fold]
        trials = {n: rows[n] for n in (finetune_name(lr) for lr in finetune_lrs) if n in rows}
        table = {n: rows[n] for n in (*ZOO_PREDICTORS, "scratch") if n in rows}
        if trials:
            pick = min(trials, key=lambda n: trials[n]["val_metrics"].get(select_metric, math.inf))
            table["finetune"] = {**trials[pick], "finetune_trials": {
                n: {"learning_rate": t["learning_rate"], f"val_{select_metric}": t["val_metrics"].get(select_metric)}
                for n, t in trials.items()}}
        out["folds"][fold] = {"splits": next(iter(rows.values()))["splits"], "rows": table}
    names = [*ZOO_PREDICTORS, "scratch", "finetune"]
    complete = [f for f, v in out["folds"].items() if all(n in v["rows"] for n in names)]
    keys = [k for k, _ in PAPER_COLUMNS + BOARD_COLUMNS + SPEED_COLUMNS]
    for n in names if complete else []:
        rows = [out["folds"][f]["rows"][n] for f in complete]
        out["mean"][n] = {**{k: _mean([r["metrics"].get(k) for r in rows]) for k in keys},
                          f"val_{select_metric}": _mean([r["val_metrics"].get(select_metric) for r in rows])}
    out["mean_over_folds"] = complete
    return out


def _mean(values: list[float | None]) -> float | None:
    return None if any(v is None for v in values) else sum(values) / len(values)


def labels(pretrained: str = PRETRAINED) -> dict[str, str]:
    """The table's row labels, ``pretrained`` being the checkpoint the fine-tuning started from."""
    return {"constant_velocity": "the zoo's `constant_velocity`", "zoo_scgan_l2": f"`{pretrained}` alone",
            "zoo_scgan": "`scgan.synthetic_2000steps` alone", "scratch": "SC-GAN-l2 from scratch",
            "finetune": f"SC-GAN-l2 fine-tuned from `{pretrained}`"}


def _cell(metrics: dict[str, Any], key: str) -> str:
    v = metrics.get(key)
    if v is None:
        return "-"
    return f"{100 * v:.1f}" if key == "miss_rate_6" else f"{v:.2f}" if "orfp" in key else f"{v:.3f}"


def table(results: dict[str, Any]) -> str:
    """Markdown: per fold its test scenario's rows, then the mean over the complete folds; the last column is the
    validation metric that picked the checkpoints (and the fine-tuning rate); then the verdict when there is one."""
    cols = PAPER_COLUMNS + BOARD_COLUMNS + SPEED_COLUMNS
    sel = results["select_metric"]
    head = ("| predictor | " + " | ".join(label.replace("MR@6", "MR@6 (%)") for _, label in cols)
            + f" | val {sel} |")
    sep = "|---|" + "---:|" * (len(cols) + 1)
    pretrained = results.get("pretrained", PRETRAINED)
    names = labels(pretrained)
    parts = []
    for fold, v in results["folds"].items():
        s = v["splits"]
        parts.append(f"**Fold {fold}**: train {s['train'][0]}, val {s['val'][0]}, test {s['test'][0]} "
                     f"(test samples: {next(iter(v['rows'].values()))['data_counts']['test']['samples']})\n")
        lines = [head, sep]
        for n, r in v["rows"].items():
            label = names[n] + (f" (lr {r['learning_rate']:g})" if n == "finetune" else "")
            lines.append(f"| {label} | " + " | ".join(_cell(r["metrics"], k) for k, _ in cols)
                         + f" | {_cell(r['val_metrics'], sel)} |")
        parts.append("\n".join(lines) + "\n")
    if results["mean"]:
        lines = [head, sep] + [f"| {names[n]} | " + " | ".join(_cell(m, k) for k, _ in cols)
                               + f" | {_cell(m, 'val_' + sel)} |" for n, m in results["mean"].items()]
        parts.append(f"**Mean over folds {results['mean_over_folds']}** (the test scenario of each)\n")
        parts.append("\n".join(lines) + "\n")
    for where, v in results.get("verdict", {}).items():
        beats = ", ".join(f"{k} {'yes' if ok else 'no'}" for k, ok in v["beats_cv"].items())
        parts.append(f"- {where}: best trained row on validation `{v['best']}`; against constant velocity: {beats}; "
                     f"fine-tuning beats scratch on min@6 ADE: {'yes' if v['finetune_beats_scratch_min_ade_6'] else 'no'}, "
                     f"beats `{pretrained}` alone: {'yes' if v['finetune_beats_zoo_min_ade_6'] else 'no'}")
    return "\n".join(parts) + "\n"


def verdict(results: dict[str, Any], select_metric: str) -> dict[str, Any]:
    """Per fold and for the mean over folds: does the best trained row (scratch or finetune, the lower
    validation ``select_metric``) beat constant velocity on the test scenario's min@6 ADE, min@6 FDE and l2
    min@20 with an ORFP no higher; does fine-tuning beat scratch and the synthetic checkpoint alone on min@6
    ADE."""
    def one(rows: dict[str, dict[str, Any]], val: dict[str, float]) -> dict[str, Any]:
        cv, ft, sc, zoo = rows["constant_velocity"], rows["finetune"], rows["scratch"], rows["zoo_scgan_l2"]
        best = "finetune" if val["finetune"] <= val["scratch"] else "scratch"
        b = rows[best]
        return {"best": best, f"val_{select_metric}": {n: val[n] for n in ("scratch", "finetune")},
                "beats_cv": {k: b[k] < cv[k] for k in ("min_ade_6", "min_fde_6", "l2_min20_avg")}
                | {"orfp_mean3_avg_not_higher": b["orfp_mean3_avg"] <= cv["orfp_mean3_avg"]},
                "finetune_beats_scratch_min_ade_6": ft["min_ade_6"] < sc["min_ade_6"],
                "finetune_beats_zoo_min_ade_6": ft["min_ade_6"] < zoo["min_ade_6"]}
    names = (*ZOO_PREDICTORS, "scratch", "finetune")
    out = {}
    for f, v in results["folds"].items():
        if all(n in v["rows"] for n in names):
            out[f"fold{f}"] = one({n: v["rows"][n]["metrics"] for n in names},
                                  {n: v["rows"][n]["val_metrics"][select_metric] for n in ("scratch", "finetune")})
    if results["mean"]:
        out["mean"] = one(results["mean"], {n: results["mean"][n][f"val_{select_metric}"] for n in ("scratch", "finetune")})
    return out


def report(opts: argparse.Namespace) -> dict[str, Any]:
    records = [json.loads(p.read_text()) for p in sorted((opts.out / "runs").glob("fold*.json"))]
    results = collect(records, opts.finetune_lrs, opts.select_metric)
    results["verdict"] = verdict(results, opts.select_metric)
    results.update(what="the Argoverse 2 sample's scenarios rotated as folds: constant velocity, the synthetic "
                        "checkpoints alone, SC-GAN-l2 from scratch and fine-tuned from the synthetic checkpoint",
                   pretrained=opts.pretrained, steps=opts.steps, seed=opts.seed, finetune_lrs=opts.finetune_lrs,
                   scratch_lr=opts.lr, select_metric=opts.select_metric, val_every=opts.val_every,
                   fit_seconds_total=round(sum(r["fit_seconds"] for r in records), 1), finished_utc=utc_now())
    write_text(opts.out / "results.json", json.dumps(results, indent=2) + "\n")
    write_text(opts.out / "table.md", table(results))
    return results


def main(argv: list[str] | None = None) -> dict[str, Any]:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--av2-root", type=Path, default=DEFAULT_AV2, help="the shared Argoverse 2 sample")
    p.add_argument("--data-dir", type=Path, default=Path(tempfile.gettempdir()) / "scgan_zoo_transfer" / "data",
                   help="the folds' datasets")
    p.add_argument("--work-dir", type=Path, default=Path(tempfile.gettempdir()) / "scgan_zoo_transfer" / "work",
                   help="checkpoints (each fit's best.ckpt) and logs")
    p.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "transfer")
    p.add_argument("--folds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--steps", type=int, default=100, help="generator steps of every trained row")
    p.add_argument("--val-every", type=int, default=20, help="generator steps between validations")
    p.add_argument("--lr", type=float, default=5e-4, help="Adam learning rate from scratch (the synthetic checkpoint's)")
    p.add_argument("--finetune-lrs", type=float, nargs="+", default=[1e-4, 2e-5],
                   help="fine-tuning learning rates tried; the fold's val scenario picks one")
    p.add_argument("--pretrained", default=PRETRAINED,
                   help="zoo name or file the fine-tuning starts from (also the untrained zoo_scgan_l2 row)")
    p.add_argument("--betas", type=float, nargs=2, default=(0.5, 0.9))
    p.add_argument("--batch-size", type=int, default=32)
    p.add_argument("--select-metric", default="l2_min20_avg", help="validation metric of the best checkpoint")
    p.add_argument("--time-stride", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--part", default="0/1", help="i/n: run every n-th job from the i-th (several processes)")
    p.add_argument("--report-only", action="store_true", help="run nothing: the tables from the run records")
    opts = p.parse_args(argv)
    i, n = (int(x) for x in opts.part.split("/"))
    if not 0 <= i < n:
        p.error(f"--part {opts.part}: want i/n with 0 <= i < n")
    torch.set_num_threads(opts.threads)
    if not opts.report_only:
        for fold, name in jobs(opts)[i::n]:
            run_job(fold, name, opts)
    results = report(opts)
    print(table(results), end="")
    return results


if __name__ == "__main__":
    main()
