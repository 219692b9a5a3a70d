"""The SC-GAN paper's Tables I-III for the zoo: train (or load) each model, test it, write the tables.

    python -m benchmarks.paper_tables --data-config configs/data/synthetic.yaml --data-root /tmp/synth \\
        --name synthetic --steps 300 --batch-size 32 --raster 64 64 1.0 10 32 --cpu-networks

Each run is exactly ``python -m scgan_zoo fit --config configs/models/<config>.yaml --config <data config>
<overrides>`` followed by ``test`` on the test split: the CLI object comes from
`scgan_zoo.cli.cli_main(args, run=False)` and this script calls ``trainer.fit`` / ``trainer.test`` on it.
The overrides are the budget (``--steps`` generator steps; Social-LSTM, which takes one optimizer step
per batch, gets ``n_critic`` times as many so every model sees the same number of training batches),
the batch size, the data root, the raster geometry of the SC-GAN critics (``--raster``, which must match
the data's), optionally small CPU networks (``--cpu-networks``) and a learning rate for the GANs
(``--gan-lr``/``--gan-betas``); in-training validation, the logger and the configs' callbacks are
turned off, and the strategy is ``auto`` (one device).

Seeds: ``--seeds N`` runs seeds 0 .. N-1 of the models in ``--multi-seed`` (default SC-GAN, SC-GAN-l2 and
GAN-concat-scene), one seed (0) of the others; tables show the mean over seeds, the CSVs also
``<column>_std`` (sample standard deviation) and ``seeds``. ``--only-seeds`` runs some of them (one per
process, to spread the seeds over several processes; the tables then cover the seeds whose runs finished).

Learning-rate search (``--lr-grid``): the paper tuned each model's generator and critic learning rates
by grid search. Here each GAN is trained with every ``G,C`` pair of the grid for ``--search-steps``
generator steps (seed 0) and the pair with the lowest ``--select-metric`` on the **validation** split
(default ``l2_mean3_avg``; the test split is never looked at) is used for all its seeds. Each trial's
record is ``runs/search/<config>.lr<G>_<C>.json``; every run JSON and table names its pick.

``constant_velocity`` (no training) is a row of every table: ``test`` through `ForecastEvaluation`.

Data: ``--data-root`` must hold a dataset, or with ``--write-data`` the one the data config's ``data.synthetic``
section describes is written there first (`configs/data/synthetic_tables.yaml`: the 2000-step protocol's world
with the larger test split the claims' intervals need); a dataset there whose splits have other scene counts
than that section's is then refused.

Outputs under ``<out>/<name>/``:

* ``runs/<config>.seed<S>.metrics.csv``: the run's training curves (losses, critic gradient norm, and the
  validation columns every ``--val-every`` generator steps, diversity included).
* ``runs/<config>.seed<S>.json`` per run: CLI arguments, seed, learning rates, generator/optimizer steps,
  training batches, batch size, data counts per split, wall times, the validation and the test metrics
  (`scgan_zoo.metrics.paper_metrics` keys + ``min20_over_mean3``), and ``test_per_scene``: per test scene the
  columns' sums and counts (`scgan_zoo.metrics.ByScene`), which the claims' bootstrap intervals resample. A run
  whose JSON exists (with the same arguments) is skipped, so a killed script resumes; a run also checkpoints
  every ``--ckpt-every`` generator steps in ``--work-dir`` and a restarted run continues from its last checkpoint (exactly:
  `TrajectoryGAN` resumes bit for bit), and a run whose final checkpoint exists is only evaluated.
* ``table1.{md,csv}`` (GAN-only comparison), ``table2.{md,csv}`` (with l2 loss) and ``table3.{md,csv}``
  (critic ablations) in the paper's column layout, and ``tables.md`` with all three and the claims
  (`benchmarks.paper_report.claims`: each with its ratio's 95% bootstrap interval over the test scenes beside
  the seeds' spread), also as ``claims.json``.

All files are written atomically (temporary file + rename). Prints a JSON summary. This module runs the
models; `benchmarks.paper_report` turns the run records into the tables (and is all a ``--report-only``
run needs).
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

import yaml

from benchmarks.common import (
    REPO,
    copy_training_log,
    data_counts,
    environment,
    evaluate,
    final_checkpoint,
    fit_resumable,
    make_cli,
    utc_now,
    write_text,
    yaml_value,
)
from benchmarks.paper_report import COLUMNS, ORACLE_COLUMNS, TABLES, collect, write_tables

UNTRAINED = {"constant_velocity"}
# Small networks for CPU budgets (the quickstart's sizes); the social models keep their paper sizes.
CPU_NETWORKS: dict[str, dict[str, Any]] = {
    "SCGAN": dict(noise_dim=16, backbone="mobilenetv3_small_050", generator_history_hidden=[64],
                  generator_decoder_hidden=[128], critic_backbone="mobilenetv3_small_050", critic_base_channels=16,
                  critic_num_blocks=4, critic_state_channels=8),
    "BaselineGAN": dict(noise_dim=16, backbone="mobilenetv3_small_050", generator_history_hidden=[64],
                        generator_decoder_hidden=[128], critic_scene_base_channels=16, critic_scene_num_blocks=4),
    "SocialGAN": {},
    "SocialLSTM": {},
    "ConstantVelocity": {},
}
MODEL_PREFIX = "--model.init_args.model.init_args."


def load_config(path: Path) -> dict[str, Any]:
    try:
        cfg = yaml.safe_load(path.read_text())
        cfg["model"]["init_args"]["model"]["class_path"]
    except (OSError, yaml.YAMLError, KeyError, TypeError) as e:
        raise SystemExit(f"{path}: not a zoo model config with model.init_args.model.class_path ({e})") from e
    return cfg


# ---------------------------------------------------------------------- one run
def run_args(config: str, opts: argparse.Namespace, ckpt_dir: Path, seed: int, steps: int,
             lrs: tuple[float, float] | None) -> list[str]:
    """The ``python -m scgan_zoo fit`` arguments of one run (``lrs``: generator and critic learning rates)."""
    path = REPO / "configs" / "models" / f"{config}.yaml"
    cfg = load_config(path)
    task_cls = cfg["model"]["class_path"].rsplit(".", 1)[1]
    model_cls = cfg["model"]["init_args"]["model"]["class_path"].rsplit(".", 1)[1]
    gan = task_cls == "TrajectoryGAN"
    steps = steps if gan else steps * opts.n_critic_equivalent
    trained = config not in UNTRAINED
    args = ["--config", str(path.relative_to(REPO)), "--config", str(opts.data_config), "--seed_everything", str(seed)]
    if trained:
        ckpt_cb = {"class_path": "lightning.pytorch.callbacks.ModelCheckpoint",
                   "init_args": {"dirpath": str(ckpt_dir), "save_last": True, "save_top_k": 0,
                                 "every_n_train_steps": opts.ckpt_every if gan else opts.ckpt_every * opts.n_critic_equivalent}}
        logger = {"class_path": "lightning.pytorch.loggers.CSVLogger", "init_args": {"save_dir": str(ckpt_dir), "name": "logs"}}
        args += ["--trainer.max_steps", str(steps), "--trainer.callbacks", yaml_value([ckpt_cb]),
                 "--trainer.logger", yaml_value(logger), "--trainer.log_every_n_steps", "30"]
        n_critic = cfg["model"]["init_args"].get("n_critic", 1) if gan else 1
        if opts.val_every and steps > opts.val_every:
            args += ["--trainer.limit_val_batches", "1.0", "--trainer.num_sanity_val_steps", "0",
                     "--trainer.check_val_every_n_epoch", "null",
                     "--trainer.val_check_interval", str(opts.val_every * n_critic * (1 if gan else opts.n_critic_equivalent))]
        else:
            args += ["--trainer.limit_val_batches", "0"]
    else:
        args += ["--trainer.callbacks", "[]", "--trainer.logger", "false", "--trainer.limit_val_batches", "0"]
    args += [
        "--trainer.accelerator", opts.accelerator, "--trainer.devices", "1", "--trainer.strategy", "auto",
        "--trainer.enable_progress_bar", "false", "--trainer.enable_model_summary", "false",
        "--trainer.default_root_dir", str(ckpt_dir),
        "--data.root", str(opts.data_root), "--data.synthetic", "null", "--data.batch_size", str(opts.batch_size),
        "--data.num_workers", str(opts.num_workers), "--data.shuffle_buffer", str(opts.shuffle_buffer),
        "--data.seed", str(seed),
    ]
    if opts.in_memory and trained:
        args += ["--data.in_memory", "true"]
    if opts.eval_batch_size:
        args += ["--data.eval_batch_size", str(opts.eval_batch_size)]
    model_args: dict[str, Any] = {}
    if opts.cpu_networks:
        model_args.update(CPU_NETWORKS[model_cls])
    if opts.raster and model_cls in ("SCGAN", "BaselineGAN"):
        h, w, res, oy, ox = opts.raster
        model_args.update(height=int(h), width=int(w), resolution=res, origin=[oy, ox])
    for k, v in model_args.items():
        args += [MODEL_PREFIX + k, yaml_value(v)]
    if gan and lrs is not None:
        for opt, lr in zip(("generator_optimizer", "critic_optimizer"), lrs, strict=True):
            args += [f"--model.init_args.{opt}.init_args.lr", str(lr)]
            if opts.gan_betas is not None:
                args += [f"--model.init_args.{opt}.init_args.betas", yaml_value(list(opts.gan_betas))]
    return args


def run_one(config: str, opts: argparse.Namespace, result_path: Path, seed: int, steps: int,
            lrs: tuple[float, float] | None, splits: tuple[str, ...] = ("val", "test")) -> dict[str, Any]:
    """Fit (resuming from this run's last checkpoint; skipped when its final checkpoint exists) and evaluate one
    run; returns its record, written atomically to ``result_path``."""
    work = opts.work_dir / opts.name / result_path.stem
    args = run_args(config, opts, work, seed, steps, lrs)
    ckpt = final_checkpoint(work, args)
    if result_path.is_file():
        old = json.loads(result_path.read_text())
        if old.get("cli_args") == args:
            return old
        raise SystemExit(f"{result_path}: exists from a run with other arguments; delete it or use another --out/--name")
    from scgan_zoo.tasks import TrajectoryGAN

    cli = make_cli(args, opts.threads)
    trainer, model, dm = cli.trainer, cli.model, cli.datamodule
    fit_s = 0.0
    if config in UNTRAINED:
        pass
    elif ckpt.is_file():
        print(f"[{result_path.stem}] evaluating the checkpoint {ckpt}", file=sys.stderr)
        model = type(model).load_from_checkpoint(ckpt, map_location="cpu")
    else:
        fit_s = fit_resumable(cli, args, work, result_path.stem)
    log_rows = copy_training_log(work, result_path.with_suffix(".metrics.csv")) if config not in UNTRAINED else 0
    t0 = time.perf_counter()
    # the test split per scene too: what the claims' bootstrap intervals over test scenes resample
    results = {split: evaluate(model, dm, split, trainer, per_scene=split == "test") for split in splits}
    test_per_scene = results.get("test", {}).pop("per_scene", None)
    eval_s = time.perf_counter() - t0
    gan = isinstance(model, TrajectoryGAN)  # SocialLSTMTask takes one optimizer step per batch
    generator_steps = int(model.generator_steps) if gan else None
    critic_steps = int(model.critic_steps) if gan else 0
    record = {
        "config": f"configs/models/{config}.yaml",
        "model": config,
        "task": type(model).__name__,
        "model_class": type(model.model).__name__,
        "parameters": sum(p.numel() for p in model.model.parameters()),
        "cli_args": args,
        "command": "python -m scgan_zoo fit " + " ".join(args),
        "seed": seed,
        "learning_rates": {"generator": lrs[0], "critic": lrs[1]} if (gan and lrs) else None,
        "generator_steps": generator_steps,
        "critic_steps": critic_steps,
        "optimizer_steps": (generator_steps or 0) + critic_steps if gan else int(trainer.global_step),
        "training_batches": critic_steps if gan else int(trainer.global_step),
        "batch_size": opts.batch_size,
        "data_root": str(opts.data_root),
        "data_config": str(opts.data_config),
        "data_counts": data_counts(opts.data_root),
        "fit_seconds": round(fit_s, 2),
        "eval_seconds": round(eval_s, 2),
        "checkpoint": str(ckpt) if config not in UNTRAINED else None,
        "training_log": result_path.with_suffix(".metrics.csv").name if log_rows else None,
        "val_metrics": results.get("val", {}),
        "metrics": results.get("test", {}),
        "test_per_scene": test_per_scene,
        "environment": environment(accelerator=opts.accelerator),
        "finished_utc": utc_now(),
    }
    write_text(result_path, json.dumps(record, indent=2) + "\n")
    return record


def seeds_to_run(config: str, opts: argparse.Namespace) -> list[int]:
    """Seeds 0 .. ``--seeds`` - 1 for the ``--multi-seed`` models, 0 for the others; only ``--only-seeds``."""
    seeds = range(opts.seeds) if config in opts.multi_seed else range(1)
    return [s for s in seeds if opts.only_seeds is None or s in opts.only_seeds]


# ---------------------------------------------------------------------- learning-rate search
def parse_lr_pair(text: str) -> tuple[float, float]:
    """``"G,C"`` (generator, critic) or ``"LR"`` (both) -> ``(G, C)``."""
    parts = [float(x) for x in text.split(",")]
    if len(parts) == 1:
        parts *= 2
    if len(parts) != 2 or min(parts) <= 0:
        raise argparse.ArgumentTypeError(f"learning-rate pair must be 'G,C' or 'LR' with positive values, got {text!r}")
    return parts[0], parts[1]


def lr_tag(lrs: tuple[float, float]) -> str:
    return f"lr{lrs[0]:g}_{lrs[1]:g}"


def search_learning_rates(config: str, opts: argparse.Namespace, out: Path) -> dict[str, Any]:
    """Train ``config`` with every pair of ``--lr-grid`` for ``--search-steps`` (seed 0) and pick the lowest
    validation ``--select-metric``; returns ``{"pick": (G, C), "trials": [...], "metric": ...}``."""
    trials = []
    for lrs in opts.lr_grid:
        rec = run_one(config, opts, out / "runs" / "search" / f"{config}.{lr_tag(lrs)}.json", 0, opts.search_steps, lrs,
                      splits=("val",))
        value = rec["val_metrics"].get(opts.select_metric, math.nan)
        trials.append({"learning_rates": list(lrs), opts.select_metric: value})
    finite = [t for t in trials if math.isfinite(t[opts.select_metric])]
    if not finite:
        raise SystemExit(f"{config}: no learning-rate trial gave a finite validation {opts.select_metric}")
    best = min(finite, key=lambda t: t[opts.select_metric])
    return {"pick": tuple(best["learning_rates"]), "trials": trials, "metric": opts.select_metric,
            "search_steps": opts.search_steps}


# ---------------------------------------------------------------------- tables
def best_seed(runs: list[dict[str, Any]], metric: str, where: Path) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """The trained runs with a finite validation ``metric`` and the one with the lowest; every such seed
    competes, and a winner whose checkpoint is gone (another machine's work dir) is an error, never
    silently replaced by the best of the seeds that happen to have a checkpoint."""
    runs = [r for r in runs if r.get("checkpoint") and math.isfinite(r.get("val_metrics", {}).get(metric, math.nan))]
    if not runs:
        raise SystemExit(f"no finished, trained run with a finite validation {metric} under {where}")
    best = min(runs, key=lambda r: r["val_metrics"][metric])
    if not Path(best["checkpoint"]).is_file():
        raise SystemExit(f"{where}: {best['model']} seed {best['seed']} is the best on validation {metric} "
                         f"({best['val_metrics'][metric]:.4f}) but its checkpoint {best['checkpoint']} is gone: "
                         f"re-run that seed (move its run JSON aside) to export it")
    return runs, best


def export_best(model: str, opts: argparse.Namespace, out: Path, tag: str) -> dict[str, Any]:
    """Export the seed of ``model`` with the lowest validation ``--select-metric`` to the zoo's weights folder
    and measure its test metrics from the exported file; returns what its zoo entry needs."""
    from scgan_zoo.zoo import WEIGHTS_DIR, export_checkpoint, load_weights_file

    pattern = f"{model}.seed*.json"
    runs = [json.loads(f.read_text()) for f in sorted((out / "runs").glob(pattern))]
    runs, best = best_seed(runs, opts.select_metric, where=out / "runs" / pattern)
    # zoo names are <registered model>.<tag>: SC-GAN-l2 is the scgan model trained with the variety loss
    name = f"scgan.l2_{tag}" if model == "scgan_l2" else f"{model}.{tag}"
    dest = WEIGHTS_DIR / f"{name}.safetensors"
    sha = export_checkpoint(Path(best["checkpoint"]), dest)
    cli = make_cli(best["cli_args"])
    cli.trainer.limit_test_batches = 1.0
    (metrics,) = cli.trainer.test(load_weights_file(dest), datamodule=cli.datamodule, verbose=False)
    return {"model": model, "name": name, "file": dest.name, "sha256": sha, "seed": best["seed"], "config": best["config"],
            "generator_steps": best["generator_steps"], "learning_rates": best.get("learning_rates"),
            "val_" + opts.select_metric: best["val_metrics"].get(opts.select_metric),
            "test_metrics_from_file": {k.removeprefix("test/"): round(float(v), 4) for k, v in sorted(metrics.items())},
            "seeds_compared": sorted(r["seed"] for r in runs)}


def prepare_tables_data(data_config: Path, root: Path) -> dict[str, int]:
    """``--write-data``: write the synthetic dataset of ``data_config``'s ``data.synthetic`` section at ``root``
    (`scgan_zoo.data.prepare.ensure_synthetic_dataset`: written when missing, finished when unfinished,
    regenerated when of another world) and check that its splits have the config's scene counts (a dataset
    there of other splits is refused, never used as the config's); returns the scenes per split."""
    from scgan_zoo.data.build import SynthDatasetConfig, synthetic_splits
    from scgan_zoo.data.prepare import ensure_synthetic_dataset

    try:
        synthetic = (yaml.safe_load(data_config.read_text()) or {})["data"]["synthetic"]
        config = SynthDatasetConfig(**synthetic)
    except (OSError, yaml.YAMLError, KeyError, TypeError) as e:
        raise SystemExit(f"{data_config}: --write-data needs a data.synthetic section of SynthDatasetConfig fields ({e!r})") from e
    ensure_synthetic_dataset(root, config, say=lambda m: print(m, file=sys.stderr, flush=True))
    want = {k: len(v) for k, v in synthetic_splits(config).items()}
    have = {k: v["scenes"] for k, v in data_counts(root).items()}
    if have != want:
        raise SystemExit(f"{root}: a dataset of {have} scenes per split is there, {data_config} asks for {want}; "
                         "move it away or choose another --data-root")
    return have


def main(argv: list[str] | None = None) -> dict[str, Any]:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data-config", type=Path, required=True, help="configs/data/<x>.yaml, merged after the model config")
    p.add_argument("--data-root", type=Path, required=True, help="an existing dataset (manifest.json + shards)")
    p.add_argument("--write-data", action="store_true",
                   help="write the data config's data.synthetic dataset at --data-root first where it holds none (or "
                        "one of another world), and refuse a dataset there whose splits have other scene counts")
    p.add_argument("--name", required=True, help="results go to <out>/<name>/")
    p.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results")
    p.add_argument("--work-dir", type=Path, default=Path(tempfile.gettempdir()) / "scgan_zoo_paper_tables",
                   help="checkpoints (a run resumes from its last one; one with its final checkpoint is only evaluated)")
    p.add_argument("--tables", nargs="+", default=list(TABLES), choices=list(TABLES))
    p.add_argument("--models", nargs="+", default=None, help="only these configs (default: every model of --tables)")
    p.add_argument("--steps", type=int, default=50000, help="generator steps per GAN")
    p.add_argument("--seeds", type=int, default=1, help="seeds 0 .. N-1 for the --multi-seed models")
    p.add_argument("--multi-seed", nargs="*", default=["scgan", "scgan_l2", "gan_concat_scene"])
    p.add_argument("--only-seeds", type=int, nargs="+", default=None,
                   help="run only these of the seeds (e.g. one seed per process, several processes at once)")
    p.add_argument("--lr-grid", type=parse_lr_pair, nargs="*", default=[],
                   help="'G,C' learning-rate pairs (or one value for both) searched per GAN on the val split")
    p.add_argument("--search-steps", type=int, default=None, help="generator steps of a search trial (default --steps)")
    p.add_argument("--select-metric", default="l2_mean3_avg", help="validation metric the search minimises")
    p.add_argument("--ckpt-every", type=int, default=250, help="generator steps between resumable checkpoints")
    p.add_argument("--val-every", type=int, default=500,
                   help="generator steps between validations during fit (curves in runs/<run>.metrics.csv); 0: none")
    p.add_argument("--n-critic-equivalent", type=int, default=3,
                   help="Social-LSTM optimizer steps per GAN generator step (the GAN configs' n_critic: equal batches)")
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--eval-batch-size", type=int, default=None)
    p.add_argument("--raster", type=float, nargs=5, metavar=("H", "W", "RES", "ORIGIN_ROW", "ORIGIN_COL"),
                   help="raster geometry of the SC-GAN and baseline critics (must match the data)")
    p.add_argument("--cpu-networks", action="store_true", help="small generator/critic networks (CPU budgets)")
    p.add_argument("--gan-lr", type=float, default=None,
                   help="Adam learning rate of both GAN optimizers (without --lr-grid)")
    p.add_argument("--gan-betas", type=float, nargs=2, default=None)
    p.add_argument("--in-memory", action="store_true", help="keep the training split in memory (small datasets)")
    p.add_argument("--num-workers", type=int, default=0)
    p.add_argument("--shuffle-buffer", type=int, default=500)
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    p.add_argument("--accelerator", default="cpu")
    p.add_argument("--report-only", action="store_true", help="run nothing: rewrite the tables from the run records")
    p.add_argument("--export-best", nargs="*", default=[], metavar="MODEL",
                   help="after the runs: export each model's best-on-validation seed to scgan_zoo/weights/<model>.<tag>.ckpt "
                        "and measure its test metrics from that file (printed as JSON, for its zoo entry)")
    p.add_argument("--export-tag", default=None, help="tag of the exported checkpoints (default: --name)")
    opts = p.parse_args(argv)
    opts.search_steps = opts.search_steps or opts.steps
    if opts.write_data and not opts.report_only:
        prepare_tables_data(opts.data_config, opts.data_root)
    if not opts.report_only and not (opts.data_root / "manifest.json").is_file():  # a report reads only records
        p.error(f"--data-root {opts.data_root}: no manifest.json (write it with `python -m scgan_zoo data ...`)")
    configs = opts.models or list(dict.fromkeys(m for t in opts.tables for m in TABLES[t][1]))
    out = opts.out / opts.name
    for config in [] if opts.report_only else configs:
        gan = load_config(REPO / "configs" / "models" / f"{config}.yaml")["model"]["class_path"].endswith("TrajectoryGAN")
        lrs = (opts.gan_lr, opts.gan_lr) if (gan and opts.gan_lr is not None) else None
        if gan and opts.lr_grid:
            search = search_learning_rates(config, opts, out)
            write_text(out / "runs" / "search" / f"{config}.pick.json", json.dumps(search, indent=2) + "\n")
            lrs = search["pick"]
        for seed in seeds_to_run(config, opts):
            run_one(config, opts, out / "runs" / f"{config}.seed{seed}.json", seed, opts.steps, lrs)
        write_tables(out, collect(out), opts.tables)  # after every model: a killed script leaves its tables
    results = collect(out)
    write_tables(out, results, opts.tables)
    summary = {m: {"seeds": r["seeds"], "generator_steps": r["generator_steps"], **{
        k: round(r["metrics"][k], 4) for k, _ in COLUMNS + ORACLE_COLUMNS if k in r["metrics"]}} for m, r in results.items()}
    exported = [export_best(m, opts, out, opts.export_tag or opts.name) for m in opts.export_best]
    print(json.dumps({"out": str(out), "runs": summary, "exported": exported}, indent=2))
    return summary


if __name__ == "__main__":
    main()
