"""The ETH/UCY pedestrian benchmark (leave-one-out): train each model on a scene's train split, select on its
val split, test on the held-out scene, and set the results beside the published Social-GAN numbers.

    python -m benchmarks.eth_ucy --root ../shared/data/eth_ucy --data-dir /tmp/eth_ucy \\
        --scenes eth hotel univ zara1 zara2 --steps 3000 --val-every 500

Per scene, the split folder ``<root>/<scene>`` is converted once with ``python -m scgan_zoo data ethucy``
into ``<data-dir>/<scene>`` (skipped when its manifest exists). Per scene and model, a run is exactly
``python -m scgan_zoo fit --config configs/models/<model>.yaml --data.root <data-dir>/<scene> <overrides>``
(the CLI object from `scgan_zoo.cli.cli_main(args, run=False)`): the budget is ``--steps`` training
batches (one generator step each for Social-GAN, whose ``n_critic`` is 1; one optimizer step each for
Social-LSTM), the validation split is scored every ``--val-every`` batches and the checkpoint with the
lowest validation ``l2_min20_avg`` (per-pedestrian best of 20) is kept: the test split is never looked at
before the end. ``constant_velocity`` and ``linear_fit`` are only evaluated.

Evaluation (val and test, from the selected checkpoint, on the CPU): the task's own ``trainer.validate`` /
``trainer.test`` with the benchmark's metrics added to it (`add_metrics`): 20 samples per pedestrian with the
zoo's fixed evaluation seeds (Social-GAN's noise drawn once per window and sample, `window_noise`, as sgan's
global noise makes each sample a joint one of the window's pedestrians), scored in the convention of the
Social-GAN code (`WindowMinDisplacementError`: per window, the sample with the lowest error summed over the
window's pedestrians; ADE/FDE averaged over pedestrians) and per pedestrian (`DisplacementError` min over 20,
the zoo's tables' convention). Social-LSTM is also scored by its mean roll-out (one prediction,
``ade_mean_rollout``), the form of the S-LSTM row the Social-GAN paper publishes (Table 1), which the table
sets beside it.

Outputs under ``<out>/eth_ucy/`` (written atomically; a finished run's JSON is not redone, a run resumes
from its last checkpoint in ``--work-dir``):

* ``runs/<scene>.<model>.json``: CLI arguments, steps, the selected checkpoint's step, wall times, data
  counts, val and test metrics; ``runs/<scene>.<model>.metrics.csv``: the training curves.
* ``table.md`` / ``table.csv``: ADE / FDE per scene and their mean (best of 20, Social-GAN's convention),
  the published SGAN-20VP-20 numbers and the gap in percent.

``--export`` copies each scene's selected Social-GAN checkpoint to ``scgan_zoo/weights/`` as
``social_gan_20vp20.eth_ucy_<scene>.ckpt`` and prints its test metrics measured from that file (JSON).
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import torch
from torch import Tensor
from torchmetrics import Metric
from torchmetrics.utilities import dim_zero_cat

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

SCENES = ("eth", "hotel", "univ", "zara1", "zara2")
MODELS = ("social_gan_20vp20", "social_lstm_eth_ucy", "constant_velocity", "linear_fit")
# Social-GAN trained as sgan trained the released models (batches of whole windows, global noise and critic, sgan's
# input frame): run on request (--models), tabled where it has runs.
# Social-LSTM trained as the original (whole windows, every pedestrian teacher-forced and scored, world axes): the same.
OPTIONAL_MODELS = ("social_gan_20vp20_released", "social_lstm_eth_ucy_joint")
SOCIAL_LSTMS = ("social_lstm_eth_ucy", "social_lstm_eth_ucy_joint")
UNTRAINED = {"constant_velocity", "linear_fit"}
DISPLAY = {"social_gan_20vp20": "Social-GAN (SGAN-20VP-20 settings)", "social_lstm_eth_ucy": "Social-LSTM",
           "social_gan_20vp20_released": "Social-GAN (trained as sgan: windows, global noise and critic)",
           "social_lstm_eth_ucy_joint": "Social-LSTM (trained as the original: whole windows, every pedestrian)",
           "constant_velocity": "Constant velocity", "linear_fit": "Linear"}
# ADE / FDE (m), best of 20, 12 predicted steps: the SGAN-20VP-20 models released with the Social-GAN code,
# as ../shared/data/eth_ucy/README.md lists them.
PUBLISHED_SGAN_20VP_20: dict[str, tuple[float, float]] = {
    "eth": (0.77, 1.39), "hotel": (0.43, 0.88), "univ": (0.75, 1.50), "zara1": (0.34, 0.68), "zara2": (0.36, 0.73),
}
EVALUATION = ("20 samples per pedestrian, fixed seeds; Social-GAN's noise drawn once per window and sample "
              "(sgan's global noise), so the window convention picks among joint samples")
# Social-LSTM is also scored by one prediction, its mean roll-out: the Social-GAN paper's S-LSTM row is a
# deterministic baseline (no best of 20).
EVALUATION_MEAN_ROLLOUT = EVALUATION + "; Social-LSTM also by its mean roll-out (ade_mean_rollout, one prediction)"
# ADE / FDE (m), 12 predicted steps, one prediction per pedestrian: S-LSTM in Table 1 of the Social-GAN paper
# (Gupta et al., CVPR 2018).
PUBLISHED_SOCIAL_LSTM: dict[str, tuple[float, float]] = {
    "eth": (1.09, 2.35), "hotel": (0.79, 1.76), "univ": (0.67, 1.40), "zara1": (0.47, 1.00), "zara2": (0.56, 1.17),
}
SELECT_METRIC = "l2_min20_avg"  # validation metric of the checkpoint selection (the task logs val/<it>)
EVAL_SAMPLES = 20
# The metrics of a run record, in its order (the mean roll-out ones for Social-LSTM only).
RECORD_KEYS = ("ade", "fde", "ade_per_actor", "fde_per_actor", "ade_mean_rollout", "fde_mean_rollout", "windows",
               "pedestrians")


# ---------------------------------------------------------------------- data
def convert_scene(root: Path, data_dir: Path, scene: str, workers: int) -> Path:
    """``<data_dir>/<scene>``, converted from ``<root>/<scene>`` by ``data ethucy`` unless it holds a dataset."""
    out = data_dir / scene
    if (out / "manifest.json").is_file():
        return out
    src = root / scene
    if not (src / "train").is_dir():
        raise SystemExit(f"--root {root}: no {scene}/train folder (the leave-one-out split folders)")
    cmd = [sys.executable, "-m", "scgan_zoo", "data", "ethucy", "--root", str(src), "--out", str(out),
           "--workers", str(workers)]
    print(f"[{scene}] converting: {' '.join(cmd)}", file=sys.stderr)
    subprocess.run(cmd, check=True)
    return out


# ---------------------------------------------------------------------- one run
def run_args(model: str, opts: argparse.Namespace, data_root: Path, work: Path) -> list[str]:
    """The ``python -m scgan_zoo fit`` arguments of one run."""
    path = REPO / "configs" / "models" / f"{model}.yaml"
    args = ["--config", str(path.relative_to(REPO)), "--seed_everything", str(opts.seed)]
    if model in UNTRAINED:
        args += ["--trainer.callbacks", "[]", "--trainer.logger", "false", "--trainer.limit_val_batches", "0"]
    else:
        last = {"class_path": "lightning.pytorch.callbacks.ModelCheckpoint",
                "init_args": {"dirpath": str(work), "save_last": True, "save_top_k": 0,
                              "every_n_train_steps": opts.ckpt_every}}
        best = {"class_path": "lightning.pytorch.callbacks.ModelCheckpoint",
                "init_args": {"dirpath": str(work), "filename": "best", "monitor": f"val/{SELECT_METRIC}",
                              "mode": "min", "save_top_k": 1, "save_last": False}}
        logger = {"class_path": "lightning.pytorch.loggers.CSVLogger", "init_args": {"save_dir": str(work), "name": "logs"}}
        args += ["--trainer.max_steps", str(opts.steps), "--trainer.callbacks", yaml_value([last, best]),
                 "--trainer.logger", yaml_value(logger), "--trainer.log_every_n_steps", "25",
                 "--trainer.val_check_interval", str(opts.val_every), "--trainer.check_val_every_n_epoch", "null",
                 "--trainer.num_sanity_val_steps", "0", "--trainer.limit_val_batches", str(opts.val_batches),
                 "--data.in_memory", "true"]
    args += ["--trainer.accelerator", opts.accelerator, "--trainer.devices", "1", "--trainer.strategy", "auto",
             "--trainer.enable_progress_bar", "false", "--trainer.enable_model_summary", "false",
             "--trainer.default_root_dir", str(work), "--data.root", str(data_root), "--data.synthetic", "null",
             "--data.batch_size", str(opts.batch_size), "--data.num_workers", "0", "--data.seed", str(opts.seed)]
    return args


def window_noise(metas: list[dict[str, Any]], samples: int, dim: int) -> torch.Tensor:
    """``[B, samples, dim]`` standard normal noise that depends only on each row's ``meta["window"]``: every
    pedestrian of a window gets the same draw for sample ``k``, as sgan's generator (``noise_mix_type='global'``)
    draws one noise vector per window and sample. Seeded by the metrics' window ids (`window_ids`)."""
    from scgan_zoo.metrics.displacement import window_ids

    seeds = (int(i) & ((1 << 63) - 1) for i in window_ids(metas))
    return torch.stack([torch.randn(samples, dim, generator=torch.Generator().manual_seed(s)) for s in seeds])


def window_samples(task: Any, batch: Any, samples: Tensor) -> Tensor:
    """``EVAL_SAMPLES`` futures per pedestrian ``[B, K, T, 2]`` from a generator with noise (Social-GAN), one
    draw per window and sample (`window_noise`), so the window convention picks among joint samples, as in the
    Social-GAN code. The predictions of the benchmark's metrics for such a model (``samples``, the task's own
    per-pedestrian draws, are not used)."""
    generator = task.model.generator
    noise = window_noise(batch.meta, EVAL_SAMPLES, generator.noise_dim)
    return generator(batch, noise=noise.to(batch.future.device))


def mean_rollout(task: Any, batch: Any, samples: Tensor) -> Tensor:
    """Social-LSTM's one deterministic prediction ``[B, 1, T, 2]`` (every agent rolled out with its predicted
    means)."""
    return task.model(batch, mean=True)


class WindowCount(Metric):
    """The number of distinct windows (``Batch.meta["window"]``) evaluated: ``update(preds, batch)``."""

    full_state_update = False

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.add_state("windows", default=[], dist_reduce_fx="cat")

    def update(self, preds: Tensor, batch: Any) -> None:
        from scgan_zoo.metrics.displacement import window_ids

        self.windows.append(window_ids(batch.meta).to(self.device))

    def compute(self) -> Tensor:
        return torch.tensor(torch.unique(dim_zero_cat(self.windows)).numel())


class ActorCount(Metric):
    """The number of actors (pedestrians) evaluated: ``update(preds [B, ...], batch)``."""

    full_state_update = False

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.add_state("count", default=torch.tensor(0, dtype=torch.int64), dist_reduce_fx="sum")

    def update(self, preds: Tensor, batch: Any) -> None:
        self.count += preds.shape[0]

    def compute(self) -> Tensor:
        return self.count


def add_metrics(task: Any) -> None:
    """The benchmark's metrics on ``task``, scored with its own seeded evaluation
    (`scgan_zoo.tasks.ForecastTask.add_evaluation_metrics`): ADE/FDE best of ``EVAL_SAMPLES`` in both conventions
    (Social-GAN's samples from `window_samples`), Social-LSTM's mean roll-out (`mean_rollout`), and the windows
    and pedestrians counted."""
    from scgan_zoo.metrics import BatchMetric, DisplacementError, WindowMinDisplacementError
    from scgan_zoo.models import SocialLSTM

    if task.hparams.eval_samples != EVAL_SAMPLES:
        raise SystemExit(f"the ETH/UCY benchmark scores {EVAL_SAMPLES} samples per pedestrian; the task's "
                         f"eval_samples is {task.hparams.eval_samples}")
    noise = getattr(getattr(task.model, "generator", None), "noise_dim", 0)
    task.add_evaluation_metrics({
        "ade": BatchMetric(WindowMinDisplacementError("avg")), "fde": BatchMetric(WindowMinDisplacementError("final")),
        "ade_per_actor": BatchMetric(DisplacementError("avg", "min")),
        "fde_per_actor": BatchMetric(DisplacementError("final", "min")),
    }, predictions=window_samples if noise else None)
    if isinstance(task.model, SocialLSTM):
        task.add_evaluation_metrics({"ade_mean_rollout": BatchMetric(DisplacementError("avg", "min")),
                                     "fde_mean_rollout": BatchMetric(DisplacementError("final", "min"))},
                                    predictions=mean_rollout)
    task.add_evaluation_metrics({"windows": WindowCount(), "pedestrians": ActorCount()})


def evaluation_of(model: str) -> str:
    """The evaluation a record of ``model`` is written with (`--reevaluate` redoes records of another)."""
    return EVALUATION_MEAN_ROLLOUT if model in SOCIAL_LSTMS else EVALUATION


def score(task: Any, dm: Any, splits: tuple[str, ...] = ("val", "test")) -> dict[str, dict[str, Any]]:
    """ADE/FDE best of 20 in both conventions per split (``"val"``, ``"test"``), with the fixed seeds; for
    Social-LSTM also of its mean roll-out (``ade_mean_rollout``, ``fde_mean_rollout``): `add_metrics` on the
    task, then its ``trainer.validate`` / ``trainer.test`` on the CPU (`benchmarks.common.evaluate`)."""
    add_metrics(task)
    out = {}
    for split in splits:
        results = evaluate(task, dm, split)
        out[split] = {k: results[k] for k in RECORD_KEYS if k in results}
    return out


def load_selected(task: Any, work: Path, fallback: Path | None = None) -> tuple[Any, Path, int]:
    """The run's `selected_checkpoint` in ``work`` (else ``fallback``) loaded as a task of ``task``'s class,
    with its path and training step."""
    chosen = selected_checkpoint(work) or fallback
    if chosen is None or not chosen.is_file():
        raise SystemExit(f"{work}: no checkpoint to evaluate (gone, or the run never validated)")
    step = int(torch.load(chosen, map_location="cpu", weights_only=False).get("global_step", -1))
    return type(task).load_from_checkpoint(chosen, map_location="cpu"), chosen, step


def reevaluate(record: dict[str, Any], result_path: Path, args: list[str], opts: argparse.Namespace) -> dict[str, Any]:
    """A finished run's val and test metrics again, from its selected checkpoint, with the current `evaluate`
    (for records written by an older evaluation); the training fields are kept."""
    cli = make_cli(args, opts.threads)
    task = cli.model
    if record.get("selected_checkpoint"):  # selected again (`selected_checkpoint`: resumed runs)
        task, chosen, step = load_selected(task, Path(record["selected_checkpoint"]).parent)
        record = {**record, "selected_checkpoint": str(chosen), "selected_step": step}
    t0 = time.perf_counter()
    results = score(task, cli.datamodule)
    record = {**record, "val_metrics": results["val"], "metrics": results["test"], "evaluation": evaluation_of(record["model"]),
              "eval_seconds": round(time.perf_counter() - t0, 2), "reevaluated_utc": utc_now()}
    write_text(result_path, json.dumps(record, indent=2) + "\n")
    return record


def checkpoint_score(path: Path) -> float:
    """The validation ``SELECT_METRIC`` a best-checkpoint file was saved with (its ModelCheckpoint's
    ``current_score``); inf when it holds none."""
    data = torch.load(path, map_location="cpu", weights_only=False)
    for key, state in data.get("callbacks", {}).items():
        if key.startswith("ModelCheckpoint") and state.get("monitor") == f"val/{SELECT_METRIC}":
            score = state.get("current_score")
            if score is not None:
                return float(score)
    return float("inf")


def selected_checkpoint(work: Path) -> Path | None:
    """The best-on-validation checkpoint of a run, None before any validation.

    A resumed run's ModelCheckpoint writes ``best-v1.ckpt`` (...) beside the ``best.ckpt`` of the process before
    it, so the candidates are compared by the score each was saved with.
    """
    candidates = sorted(work.glob("best*.ckpt"))
    return min(candidates, key=checkpoint_score) if candidates else None


def run_one(scene: str, model: str, opts: argparse.Namespace, data_root: Path, out: Path) -> dict[str, Any]:
    """Fit (resuming), select on val, evaluate val and test; returns the run record (also written to JSON)."""
    result_path = out / "runs" / f"{scene}.{model}.json"
    work = opts.work_dir / "eth_ucy" / f"{scene}.{model}"
    args = run_args(model, opts, data_root, work)
    if result_path.is_file():
        old = json.loads(result_path.read_text())
        if old.get("cli_args") != args:
            raise SystemExit(f"{result_path}: exists from a run with other arguments; delete it or use another --out")
        if not opts.reevaluate or old.get("evaluation") == evaluation_of(model):
            return old
        return reevaluate(old, result_path, args, opts)
    cli = make_cli(args, opts.threads)
    task, dm = cli.model, cli.datamodule
    final = final_checkpoint(work, args)
    fit_s = 0.0
    if model not in UNTRAINED and not final.is_file():
        fit_s = fit_resumable(cli, args, work, f"{scene}.{model}")
    chosen, selected_step = None, None
    if model not in UNTRAINED:
        task, chosen, selected_step = load_selected(task, work, final)
    t0 = time.perf_counter()
    results = score(task, dm)
    eval_s = time.perf_counter() - t0
    log_rows = copy_training_log(work, result_path.with_suffix(".metrics.csv")) if model not in UNTRAINED else 0
    record = {
        "scene": scene, "model": model, "config": f"configs/models/{model}.yaml", "task": type(task).__name__,
        "cli_args": args, "command": "python -m scgan_zoo fit " + " ".join(args), "seed": opts.seed,
        "training_batches": None if model in UNTRAINED else opts.steps,
        "selected_checkpoint": str(chosen) if chosen else None, "selected_step": selected_step,
        "selection": None if model in UNTRAINED else f"lowest val/{SELECT_METRIC} every {opts.val_every} batches",
        "batch_size": opts.batch_size, "data_root": str(data_root), "data_counts": data_counts(data_root),
        "fit_seconds": round(fit_s, 2), "eval_seconds": round(eval_s, 2),
        "training_log": result_path.with_suffix(".metrics.csv").name if log_rows else None,
        "val_metrics": results["val"], "metrics": results["test"], "evaluation": evaluation_of(model),
        "environment": environment(accelerator=opts.accelerator, evaluation_device="cpu"),
        "finished_utc": utc_now(),
    }
    write_text(result_path, json.dumps(record, indent=2) + "\n")
    return record


# ---------------------------------------------------------------------- tables
def gap_percent(ours: float, published: float) -> float:
    """``100 (ours - published) / published``: positive = worse than published."""
    return 100.0 * (ours - published) / published


def collect(out: Path) -> dict[tuple[str, str], dict[str, Any]]:
    runs = {}
    for f in sorted((out / "runs").glob("*.json")):
        r = json.loads(f.read_text())
        runs[(r["scene"], r["model"])] = r
    return runs


def tabled(runs: dict[tuple[str, str], dict[str, Any]]) -> list[str]:
    """The models of the tables: `MODELS`, and the `OPTIONAL_MODELS` that have runs."""
    return [*MODELS, *(m for m in OPTIONAL_MODELS if any(mm == m for _, mm in runs))]


def write_tables(out: Path, runs: dict[tuple[str, str], dict[str, Any]], scenes: list[str], models: list[str]) -> None:
    """``table.md`` (models x scenes, ADE / FDE, their mean, the published SGAN-20VP-20 row and the gap of
    ours) and ``table.csv`` (one row per scene and model)."""
    def cell(r: dict[str, Any] | None) -> str:
        return f"{r['metrics']['ade']:.2f} / {r['metrics']['fde']:.2f}" if r else "n/a"

    def mean_cell(values: list[tuple[float, float]]) -> str:
        if len(values) != len(scenes):
            return "n/a"
        return f"{sum(a for a, _ in values) / len(values):.2f} / {sum(f for _, f in values) / len(values):.2f}"

    head = ["Model", *(s.upper() for s in scenes), "AVG"]
    lines = ["| " + " | ".join(head) + " |", "|---|" + "---:|" * (len(head) - 1)]
    mean_rollouts: dict[str, list[tuple[float, float] | None]] = {}
    for m in models:
        rs = [runs.get((s, m)) for s in scenes]
        vals = [(r["metrics"]["ade"], r["metrics"]["fde"]) for r in rs if r]
        lines.append(f"| {DISPLAY.get(m, m)} | " + " | ".join(cell(r) for r in rs) + f" | {mean_cell(vals)} |")
        if m in SOCIAL_LSTMS:
            one = [(r["metrics"]["ade_mean_rollout"], r["metrics"]["fde_mean_rollout"])
                   if r and "ade_mean_rollout" in r["metrics"] else None for r in rs]
            mean_rollouts[m] = one
            lines.append(f"| {DISPLAY.get(m, m)}, mean roll-out (one prediction) | "
                         + " | ".join(f"{v[0]:.2f} / {v[1]:.2f}" if v else "n/a" for v in one)
                         + f" | {mean_cell([v for v in one if v])} |")
    pub = [PUBLISHED_SGAN_20VP_20[s] for s in scenes]
    lines.append("| SGAN-20VP-20 (published) | " + " | ".join(f"{a:.2f} / {f:.2f}" for a, f in pub)
                 + f" | {mean_cell(pub)} |")
    gaps = []
    for s in scenes:
        r = runs.get((s, "social_gan_20vp20"))
        a, f = PUBLISHED_SGAN_20VP_20[s]
        gaps.append(f"{gap_percent(r['metrics']['ade'], a):+.0f}% / {gap_percent(r['metrics']['fde'], f):+.0f}%"
                    if r else "n/a")
    lines.append("| gap of our Social-GAN to published | " + " | ".join(gaps) + " | |")
    if mean_rollouts:
        pub = [PUBLISHED_SOCIAL_LSTM[s] for s in scenes]
        lines.append("| S-LSTM (published in the Social-GAN paper, one prediction) | "
                     + " | ".join(f"{a:.2f} / {f:.2f}" for a, f in pub) + f" | {mean_cell(pub)} |")
        for m, one in mean_rollouts.items():
            gaps = [f"{gap_percent(v[0], a):+.0f}% / {gap_percent(v[1], f):+.0f}%" if v else "n/a"
                    for v, (a, f) in zip(one, pub, strict=True)]
            lines.append(f"| gap of the mean roll-out of {DISPLAY.get(m, m)} to S-LSTM | " + " | ".join(gaps) + " | |")
    budgets = []
    for m in models:
        steps = sorted({r["training_batches"] for (_, mm), r in runs.items() if mm == m and r.get("training_batches")})
        if steps:
            budgets.append(f"{DISPLAY.get(m, m)} {', '.join(map(str, steps))}")
    windowed = [DISPLAY[m] for m in ("social_gan_20vp20_released", "social_lstm_eth_ucy_joint") if m in models]
    windows_note = f" (of 64 windows for {' and '.join(windowed)})" if windowed else ""
    text = ("### ETH/UCY (leave-one-out), ADE / FDE (m), best of 20, Social-GAN's convention\n\n"
            "Per window, the sample with the lowest error summed over its pedestrians, then averaged over "
            "pedestrians (`WindowMinDisplacementError`; Social-GAN's noise is drawn once per window and sample, as "
            "sgan's global noise, so its samples are joint ones of the window); 8 observed and 12 predicted steps "
            "at 0.4 s. Training "
            f"batches of 64 pedestrians{windows_note}: {'; '.join(budgets) or '-'}; the "
            f"checkpoint with the lowest validation `{SELECT_METRIC}` (per-pedestrian best of 20). Gap: "
            "100 (ours - published) / published. Social-LSTM's mean roll-out (every agent follows its predicted "
            "means) is its one prediction, to compare with the S-LSTM row of the Social-GAN paper's Table 1, a "
            "deterministic baseline there. Per-run records: `runs/<scene>.<model>.json`.\n\n"
            + "\n".join(lines) + "\n")
    write_text(out / "table.md", text)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["scene", "model", "ade", "fde", "ade_per_actor", "fde_per_actor", "windows", "pedestrians",
                "published_sgan_20vp20_ade", "published_sgan_20vp20_fde", "ade_gap_pct", "fde_gap_pct",
                "training_batches", "selected_step", "ade_mean_rollout", "fde_mean_rollout",
                "published_social_lstm_ade", "published_social_lstm_fde"])
    for s in scenes:
        for m in models:
            r = runs.get((s, m))
            if not r:
                continue
            mt, (pa, pf) = r["metrics"], PUBLISHED_SGAN_20VP_20[s]
            w.writerow([s, m, *(f"{mt[k]:.4f}" for k in ("ade", "fde", "ade_per_actor", "fde_per_actor")),
                        mt["windows"], mt["pedestrians"], pa, pf, f"{gap_percent(mt['ade'], pa):.1f}",
                        f"{gap_percent(mt['fde'], pf):.1f}", r.get("training_batches") or "",
                        "" if r.get("selected_step") is None else r["selected_step"],
                        *(f"{mt[k]:.4f}" if k in mt else "" for k in ("ade_mean_rollout", "fde_mean_rollout")),
                        *(PUBLISHED_SOCIAL_LSTM[s] if m in SOCIAL_LSTMS else ("", ""))])
    write_text(out / "table.csv", buf.getvalue())


# ---------------------------------------------------------------------- export
def export(scene: str, out: Path, data_root: Path) -> dict[str, Any]:
    """Copy the scene's selected Social-GAN checkpoint into the zoo and measure its test metrics from the file."""
    from scgan_zoo.zoo import WEIGHTS_DIR, export_checkpoint, load_weights_file

    r = json.loads((out / "runs" / f"{scene}.social_gan_20vp20.json").read_text())
    src = Path(r["selected_checkpoint"] or "")
    if not src.is_file():
        raise SystemExit(f"--export {scene}: the selected checkpoint {src} is gone (another machine's work dir?)")
    name = f"social_gan_20vp20.eth_ucy_{scene}"
    dest = WEIGHTS_DIR / f"{name}.safetensors"
    sha = export_checkpoint(src, dest)
    dm = make_cli(r["cli_args"]).datamodule
    task = load_weights_file(dest)
    return {"name": name, "file": dest.name, "sha256": sha, "selected_step": r["selected_step"],
            "test_metrics_from_file": {k: round(v, 4) if isinstance(v, float) else v
                                       for k, v in score(task, dm, ("test",))["test"].items()}}


def main(argv: list[str] | None = None) -> dict[str, Any]:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--root", type=Path, default=REPO.parent / "shared" / "data" / "eth_ucy",
                   help="the folder of the leave-one-out scene folders (<scene>/{train,val,test}/*.txt)")
    p.add_argument("--data-dir", type=Path, required=True, help="converted datasets, one folder per scene")
    p.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results")
    p.add_argument("--work-dir", type=Path, default=Path(tempfile.gettempdir()) / "scgan_zoo_eth_ucy",
                   help="checkpoints (a run resumes from its last one)")
    p.add_argument("--scenes", nargs="+", default=list(SCENES), choices=list(SCENES))
    p.add_argument("--models", nargs="+", default=list(MODELS), choices=[*MODELS, *OPTIONAL_MODELS])
    p.add_argument("--steps", type=int, default=9012, help="training batches per trained model (SGAN-20VP-20: 9012)")
    p.add_argument("--val-every", type=int, default=1000, help="training batches between validations (selection)")
    p.add_argument("--val-batches", type=float, default=1.0,
                   help="validation batches per validation during fit (a fraction or a count; 1.0 = all)")
    p.add_argument("--ckpt-every", type=int, default=250, help="training batches between resumable checkpoints")
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--workers", type=int, default=1, help="processes of the one-time conversion")
    p.add_argument("--accelerator", default="cpu")
    p.add_argument("--report-only", action="store_true", help="run nothing: rewrite the tables from the records")
    p.add_argument("--reevaluate", action="store_true",
                   help="re-score finished runs whose records predate the current evaluation (from their checkpoints)")
    p.add_argument("--export", action="store_true", help="copy each scene's Social-GAN checkpoint into the zoo")
    opts = p.parse_args(argv)
    if opts.val_batches > 1:
        opts.val_batches = int(opts.val_batches)
    out = opts.out / "eth_ucy"
    for scene in [] if opts.report_only else opts.scenes:
        data_root = convert_scene(opts.root, opts.data_dir, scene, opts.workers)
        for model in opts.models:
            run_one(scene, model, opts, data_root, out)
            write_tables(out, collect(out), list(SCENES), tabled(collect(out)))  # a killed script leaves its tables
    runs = collect(out)
    write_tables(out, runs, list(SCENES), tabled(runs))
    exported = [export(s, out, opts.data_dir / s) for s in opts.scenes] if opts.export else []
    summary = {f"{s}.{m}": {k: round(r["metrics"][k], 4) for k in ("ade", "fde", "ade_per_actor", "fde_per_actor")}
               for (s, m), r in sorted(runs.items())}
    print(json.dumps({"out": str(out), "runs": summary, "exported": exported}, indent=2))
    return summary


if __name__ == "__main__":
    main()
