"""Argoverse 2 in the leaderboard's terms: SC-GAN-l2 (CPU size) and constant velocity in the benchmark
layout (5 s history, 6 s future at 10 Hz), scored as the leaderboard scores (K = 1 and 6 weighted modes),
with DAC, ORD/ORFP and a per-manoeuvre table, and a submission file written, read back and scored.

    python -m benchmarks.av2_benchmark --root ../shared/data/argoverse2/sample --data-dir /tmp/av2_benchmark \\
        --steps 300

Steps (each a public zoo API; nothing here is special to this script):

1. ``data av2`` twice with the same scenario split (``--split hash``, no val, a third of the scenarios in
   test): every moving vehicle with a full 11 s window (training) and the focal tracks only (the benchmark's
   targets), both on the CPU raster (64 x 64 at 1 m/px).
2. ``fit --config configs/av2_benchmark.yaml`` on the first one's train split for ``--steps`` generator steps.
3. Per model, ``trainer.test`` on the test split of both (on the CPU) with the benchmark's metrics added to the
   task (`add_metrics`): 20 samples per actor with the zoo's evaluation seeds, made into 6 weighted modes
   (`samples_to_modes`), scored by `LeaderboardFromSamples` overall and per manoeuvre class (`ByManoeuvre`),
   and ORD/ORFP over all targets and over lane-graph regions only (mean of 3 samples).
4. ``predict`` with `AV2SubmissionWriter` on the focal test split, then `score_submission` (the
   ``python -m scgan_zoo score`` command): the leaderboard metrics again from the file, and DAC.

Outputs under ``<out>/av2_benchmark/``: ``results.json`` (everything, with the commands and data counts) and
``table.md``. The data is the three-scenario sample: the numbers show the protocol runs, not how good a
model is (see ``benchmarks/README.md``).
"""

from __future__ import annotations

import argparse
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

from benchmarks.common import (
    REPO,
    data_counts,
    environment,
    evaluate,
    make_cli,
    utc_now,
    write_text,
    yaml_value,
)

LAYOUT_ARGS = ["--history_steps", "50", "--history_dt", "0.1", "--future_steps", "60", "--future_dt", "0.1"]
CPU_RASTER = ["--raster_height", "64", "--raster_width", "64", "--raster_resolution", "1.0", "--raster_origin", "[10, 32]",
              "--field_height", "150", "--field_width", "100", "--field_resolution", "1.0", "--field_origin", "[50, 50]"]
SPLIT_ARGS = ["--split", "hash", "--val_fraction", "0.0", "--test_fraction", "0.34", "--scenes_per_shard", "1"]
LEADERBOARD_COLUMNS = ["min_ade_1", "min_fde_1", "miss_rate_1", "min_ade_6", "min_fde_6", "miss_rate_6",
                       "brier_min_fde_6"]


def convert(root: Path, out: Path, targets: str, raster: list[str]) -> Path:
    if not (out / "manifest.json").is_file():
        cmd = [sys.executable, "-m", "scgan_zoo", "data", "av2", "--root", str(root), "--out", str(out),
               "--targets", targets, *LAYOUT_ARGS, *raster, *SPLIT_ARGS]
        print("converting:", " ".join(cmd), file=sys.stderr)
        subprocess.run(cmd, check=True)
    return out


def common_args(opts: argparse.Namespace, work: Path, root: Path) -> list[str]:
    return ["--trainer.accelerator", "cpu", "--trainer.devices", "1", "--trainer.strategy", "auto",
            "--trainer.enable_progress_bar", "false", "--trainer.enable_model_summary", "false",
            "--trainer.default_root_dir", str(work), "--data.root", str(root), "--data.num_workers", "0",
            "--data.batch_size", str(opts.batch_size), "--seed_everything", str(opts.seed)]


class StatusCount(Metric):
    """Evaluated actors per drivable-region status (``Batch.meta["drivable_status"]``, one of
    `scgan_zoo.render.drivable.STATUSES`): ``update(preds, batch)``; ``compute()`` gives ``{status: actors}``."""

    full_state_update = False

    def __init__(self, **kwargs: Any) -> None:
        from scgan_zoo.render.drivable import STATUSES

        super().__init__(**kwargs)
        self.statuses = STATUSES
        self.add_state("counts", default=torch.zeros(len(STATUSES), dtype=torch.int64), dist_reduce_fx="sum")

    def update(self, preds: Tensor, batch: Any) -> None:
        for m in batch.meta:
            if m.get("drivable_status") not in self.statuses:
                raise ValueError(f"drivable_status {m.get('drivable_status')!r} of {m.get('scene_id')} is none of "
                                 f"{self.statuses}")
            self.counts[self.statuses.index(m["drivable_status"])] += 1

    def compute(self) -> dict[str, Tensor]:
        return {s: c for s, c in zip(self.statuses, self.counts, strict=True) if int(c) > 0}


def add_metrics(task: Any) -> None:
    """The benchmark's metrics on ``task``, scored with its own seeded evaluation
    (`scgan_zoo.tasks.ForecastTask.add_evaluation_metrics`): the leaderboard's (``board``), per manoeuvre class,
    ORD/ORFP (also over lane-graph regions only) and the actors per drivable-region status."""
    from torchmetrics import MetricCollection

    from scgan_zoo.metrics import (
        BatchMetric,
        ByManoeuvre,
        LeaderboardFromSamples,
        OffRoadDistance,
        OffRoadFalsePositive,
    )

    if task.hparams.eval_samples != 20:
        raise SystemExit(f"the AV2 benchmark scores 20 samples per actor; the task's eval_samples is "
                         f"{task.hparams.eval_samples}")
    task.add_evaluation_metrics({
        "board": LeaderboardFromSamples(),
        "offroad": MetricCollection({
            "ord_mean3_avg": BatchMetric(OffRoadDistance("avg"), 3),
            "orfp_mean3_avg": BatchMetric(OffRoadFalsePositive("avg"), 3),
            "ord_mean3_avg_lane_graph": BatchMetric(OffRoadDistance("avg", statuses=("lane_graph",)), 3),
            "orfp_mean3_avg_lane_graph": BatchMetric(OffRoadFalsePositive("avg", statuses=("lane_graph",)), 3),
        }, compute_groups=False),
        "by_manoeuvre": ByManoeuvre(MetricCollection({"board": LeaderboardFromSamples()})),
        "drivable_status": StatusCount(),
    })


def score(task: Any, dm: Any) -> dict[str, Any]:
    """Leaderboard metrics (overall and per manoeuvre) and ORD/ORFP of ``task`` on the test split (the task's
    ``trainer.test`` with `add_metrics`, on the CPU)."""
    r = evaluate(task, dm, "test")
    return {**r["board"], **r["offroad"], "drivable_status": r["drivable_status"], "by_manoeuvre": r["by_manoeuvre"]}


def run(opts: argparse.Namespace) -> dict[str, Any]:
    from scgan_zoo.data.manifest import read_manifest, split_scenes
    from scgan_zoo.tasks import ForecastEvaluation, score_submission

    torch.set_num_threads(opts.threads)
    raster = CPU_RASTER
    train_root = convert(opts.root, opts.data_dir / "all_targets", "all", raster)
    focal_root = convert(opts.root, opts.data_dir / "focal", "focal", raster)
    work = opts.work_dir
    config = "configs/av2_benchmark.yaml"
    fit_args = ["--config", str(REPO / config), *common_args(opts, work / "fit", train_root),
                "--trainer.max_steps", str(opts.steps), "--trainer.limit_val_batches", "0",
                "--trainer.logger", "false", "--trainer.callbacks", yaml_value([{
                    "class_path": "lightning.pytorch.callbacks.ModelCheckpoint",
                    "init_args": {"dirpath": str(work / "fit"), "save_last": True, "save_top_k": 0,
                                  "every_n_train_steps": max(1, opts.steps // 4)}}])]
    ckpt = work / "fit" / "last.ckpt"
    fitted = make_cli(fit_args)
    t0 = time.perf_counter()
    if not (ckpt.is_file() and torch.load(ckpt, map_location="cpu", weights_only=False)["global_step"] >= opts.steps):
        fitted.trainer.fit(fitted.model, datamodule=fitted.datamodule, ckpt_path=str(ckpt) if ckpt.is_file() else None)
    fit_s = time.perf_counter() - t0
    scgan = type(fitted.model).load_from_checkpoint(ckpt, map_location="cpu")
    cv = ForecastEvaluation(model=make_cli(["--config", str(REPO / "configs/models/constant_velocity.yaml"),
                                       *common_args(opts, work / "cv", focal_root), "--data.synthetic", "null",
                                       "--trainer.logger", "false", "--trainer.callbacks", "[]"]).model.model)
    results: dict[str, Any] = {"models": {}}
    for name, task in (("scgan_l2", scgan), ("constant_velocity", cv)):
        entry: dict[str, Any] = {}
        add_metrics(task)
        for targets, root in (("focal", focal_root), ("all_targets", train_root)):
            dm = make_cli(["--config", str(REPO / config), *common_args(opts, work / "eval", root), "--trainer.logger",
                           "false", "--trainer.callbacks", "[]"]).datamodule
            entry[targets] = score(task, dm)
        # the submission: predict on the focal test split, the file read back and scored from the raw folder
        sub = opts.out / "av2_benchmark" / f"{name}.submission.parquet" if opts.keep_submissions else work / f"{name}.parquet"
        writer = {"class_path": "scgan_zoo.tasks.AV2SubmissionWriter", "init_args": {"output_file": str(sub), "k": 6}}
        pred = make_cli(["--config", str(REPO / config), *common_args(opts, work / "predict", focal_root),
                    "--trainer.logger", "false", "--trainer.callbacks", yaml_value([writer]), "--data.predict_split", "test"])
        pred.trainer.predict(task, datamodule=pred.datamodule, return_predictions=False)
        # against the test split's scenarios: the folder also holds the train ones
        test_ids = split_scenes(focal_root, read_manifest(focal_root), "test")[0]
        entry["submission_scored"] = score_submission(sub, opts.root, scenarios=test_ids)
        results["models"][name] = entry
    results.update({
        "commands": {"fit": "python -m scgan_zoo fit " + " ".join(fit_args),
                     "score": f"python -m scgan_zoo score --predictions <file> --root {opts.root}"},
        "steps": opts.steps, "batch_size": opts.batch_size, "fit_seconds": round(fit_s, 1),
        "data_counts": {"all_targets": data_counts(train_root), "focal": data_counts(focal_root)},
        "environment": environment(evaluation_device="cpu"),
        "finished_utc": utc_now(),
    })
    write_outputs(opts.out / "av2_benchmark", results)
    return results


def write_outputs(out: Path, results: dict[str, Any]) -> None:
    write_text(out / "results.json", json.dumps(results, indent=2) + "\n")
    head = ["model", "targets", *LEADERBOARD_COLUMNS, "DAC_6", "ORD avg (m)", "ORD lane graph (m)", "ORFP avg (%)", "actors"]
    lines = ["| " + " | ".join(head) + " |", "|---|---|" + "---:|" * (len(head) - 2)]
    for name, entry in results["models"].items():
        for targets in ("focal", "all_targets"):
            r = entry[targets]
            dac = entry["submission_scored"]["dac_6"] if targets == "focal" else float("nan")
            actors = sum(v for v in r["drivable_status"].values())
            lines.append("| " + " | ".join([name, targets, *(f"{r[c]:.3f}" for c in LEADERBOARD_COLUMNS), f"{dac:.3f}",
                                            f"{r['ord_mean3_avg']:.3f}", f"{r['ord_mean3_avg_lane_graph']:.3f}",
                                            f"{r['orfp_mean3_avg']:.2f}", str(actors)]) + " |")
    man = ["| model | targets | manoeuvre | actors | min_ade_6 | min_fde_6 | miss_rate_6 | brier_min_fde_6 |",
           "|---|---|---|---:|---:|---:|---:|---:|"]
    for name, entry in results["models"].items():
        for targets in ("focal", "all_targets"):
            for cls, v in entry[targets]["by_manoeuvre"].items():
                man.append(f"| {name} | {targets} | {cls} | {v['actors']} | {v['min_ade_6']:.3f} | {v['min_fde_6']:.3f} | "
                           f"{v['miss_rate_6']:.2f} | {v['brier_min_fde_6']:.3f} |")
    text = ("### Argoverse 2 sample in the benchmark layout (K weighted modes from 20 samples)\n\n"
            f"SC-GAN-l2 at the CPU size, {results['steps']} generator steps on the sample's training targets; "
            "the test split is one scenario (its focal track; `all_targets`: its other moving vehicles too). "
            "DAC from the submission file (`python -m scgan_zoo score`). Three scenes: these numbers check the "
            "protocol, they do not rank models.\n\n" + "\n".join(lines) + "\n\nPer manoeuvre of the ground truth:\n\n"
            + "\n".join(man) + "\n")
    write_text(out / "table.md", text)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--root", type=Path, default=REPO.parent / "shared" / "data" / "argoverse2" / "sample")
    p.add_argument("--data-dir", type=Path, required=True)
    p.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results")
    p.add_argument("--work-dir", type=Path, default=Path(tempfile.gettempdir()) / "scgan_zoo_av2_benchmark")
    p.add_argument("--steps", type=int, default=300, help="SC-GAN-l2 generator steps")
    p.add_argument("--batch-size", type=int, default=16)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--keep-submissions", action="store_true", help="write the submission files beside the results")
    results = run(p.parse_args(argv))
    print(json.dumps({m: e["submission_scored"] for m, e in results["models"].items()}, indent=2))
    return results


if __name__ == "__main__":
    main()
