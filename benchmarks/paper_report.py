"""The paper tables' report: the seeds of each model aggregated, and the tables, the claims and their files.

`collect` reads every finished run record under ``<out>/runs`` and aggregates it per model (`aggregate`: mean,
sample standard deviation and count over the seeds); `write_tables` writes ``table1..3.{md,csv}``,
``claims.json`` and ``tables.md`` from them (`paper_tables` runs the models, this module only reads records).

`claims` checks the paper's findings (`CLAIMS`) on the seed means. Each claim's ratio gets a 95% bootstrap
interval over the test scenes (`scene_interval`): the records' ``test_per_scene`` sums and counts, the scenes
resampled with replacement, one resample for both sides and every seed, the statistic the ratio of the seed
means (`scgan_zoo.metrics.functional.bootstrap`). Records written before per-scene results were kept load as
before and give no interval (the claims table says which).
"""

from __future__ import annotations

import csv
import io
import json
import math
import statistics
from pathlib import Path
from typing import Any

from benchmarks.common import write_text

TABLES: dict[str, tuple[str, list[str]]] = {
    "table1": ("Table I: GAN-only comparison",
               ["constant_velocity", "gan_no_scene", "gan_concat_scene", "gan_lstm_no_scene", "gan_lstm_concat_scene",
                "scgan"]),
    "table2": ("Table II: with the l2 loss", ["constant_velocity", "social_lstm", "social_gan", "scgan_l2"]),
    "table3": ("Table III: critic ablations",
               ["constant_velocity", "scgan_1channel", "scgan_mnet", "scgan_no_scene", "scgan"]),
}
DISPLAY = {
    "gan_no_scene": "GAN-no-scene", "gan_concat_scene": "GAN-concat-scene", "gan_lstm_no_scene": "GAN-LSTM-no-scene",
    "gan_lstm_concat_scene": "GAN-LSTM-concat-scene", "scgan": "SC-GAN", "social_lstm": "Social-LSTM",
    "social_gan": "Social-GAN", "scgan_l2": "SC-GAN-l2", "scgan_1channel": "SC-GAN-1channel",
    "scgan_mnet": "SC-GAN-MNet", "scgan_no_scene": "SC-GAN-no-scene", "constant_velocity": "Constant velocity",
}
# (paper_metrics key, column header): l2 / ORD / ORFP mean@3, then l2 min@3 and min@20; avg and final each.
COLUMNS: list[tuple[str, str]] = [
    ("l2_mean3_avg", "l2 mean@3 avg (m)"), ("l2_mean3_final", "l2 mean@3 final (m)"),
    ("ord_mean3_avg", "ORD mean@3 avg (m)"), ("ord_mean3_final", "ORD mean@3 final (m)"),
    ("orfp_mean3_avg", "ORFP mean@3 avg (%)"), ("orfp_mean3_final", "ORFP mean@3 final (%)"),
    ("l2_min3_avg", "l2 min@3 avg (m)"), ("l2_min3_final", "l2 min@3 final (m)"),
    ("l2_min20_avg", "l2 min@20 avg (m)"), ("l2_min20_final", "l2 min@20 final (m)"),
    # diversity (not paper columns): spread of the 20 samples' 4 s points, and min@20 / mean@3 (1 = collapsed)
    ("spread20_final", "spread@20 final (m)"), ("min20_over_mean3", "min@20 / mean@3"),
]
# `scgan_zoo.metrics.oracle_metrics` keys: against the synthetic world's distribution oracle (a table shows them
# when one of its records has them): coverage and precision of the 20 samples, and a perfect sampler's l2.
ORACLE_COLUMNS: list[tuple[str, str]] = [
    ("oracle_coverage20", "oracle coverage@20"), ("oracle_precision20", "oracle precision@20"),
    ("oracle_mean3_avg", "oracle's l2 mean@3 avg (m)"), ("oracle_min20_avg", "oracle's l2 min@20 avg (m)"),
]


def table_columns(models: list[str], results: dict[str, dict[str, Any]]) -> list[tuple[str, str]]:
    """`COLUMNS`, and `ORACLE_COLUMNS` where a record of ``models`` has them (synthetic data with the oracle)."""
    oracle = any(k in results[m]["metrics"] for m in models if m in results for k, _ in ORACLE_COLUMNS)
    return COLUMNS + ORACLE_COLUMNS if oracle else COLUMNS


def aggregate(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Mean, sample std and count over the seeds of one model, per column; plus the shared fields, each seed's
    test metrics (``seed_metrics``) and each seed's per-scene test record where it has one (``seed_per_scene``;
    records written before per-scene results were recorded have none)."""
    first = records[0]
    mean, std = {}, {}
    for k, _ in COLUMNS + ORACLE_COLUMNS:
        vals = [r["metrics"][k] for r in records if k in r["metrics"]]
        if vals:
            mean[k] = statistics.fmean(vals)
            std[k] = statistics.stdev(vals) if len(vals) > 1 else math.nan
    per_seed = {r["seed"]: r["metrics"] for r in records}
    scenes = {r["seed"]: r["test_per_scene"] for r in records if r.get("test_per_scene")}
    shared = {k: v for k, v in first.items() if k != "test_per_scene"}
    return {**shared, "metrics": mean, "metrics_std": std, "seeds": sorted(per_seed), "seed_metrics": per_seed,
            "seed_per_scene": scenes}


def _cell(agg: dict[str, Any] | None, k: str) -> str:
    if not agg or k not in agg["metrics"]:
        return "n/a"
    value, sd = agg["metrics"][k], agg["metrics_std"].get(k, math.nan)
    return f"{value:.3f} ± {sd:.3f}" if math.isfinite(sd) else f"{value:.3f}"


def _lr_cell(agg: dict[str, Any] | None) -> str:
    lr = agg.get("learning_rates") if agg else None
    return f"{lr['generator']:g} / {lr['critic']:g}" if lr else "-"


def table_rows(models: list[str], results: dict[str, dict[str, Any]]) -> list[list[str]]:
    rows = []
    columns = table_columns(models, results)
    for m in models:
        agg = results.get(m)
        seeds = str(len(agg["seeds"])) if agg else "0"
        rows.append([DISPLAY.get(m, m), *(_cell(agg, k) for k, _ in columns), seeds, _lr_cell(agg)])
    return rows


def markdown_table(title: str, models: list[str], results: dict[str, dict[str, Any]]) -> str:
    columns = table_columns(models, results)
    head = ["Model", *(h for _, h in columns), "seeds", "lr G / C"]
    lines = [f"### {title}", "", "| " + " | ".join(head) + " |",
             "|" + "|".join(["---"] + ["---:"] * (len(columns) + 1) + ["---"]) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in table_rows(models, results)]
    return "\n".join(lines) + "\n"


def csv_table(models: list[str], results: dict[str, dict[str, Any]]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    columns = table_columns(models, results)
    cols = [x for k, _ in columns for x in (k, f"{k}_std")]
    w.writerow(["model", "name", *cols, "seeds", "generator_lr", "critic_lr", "generator_steps", "training_batches",
                "batch_size", "train_samples", "test_samples", "config"])
    for m in models:
        r = results.get(m)
        if r is None:
            continue
        c = r["data_counts"]
        lr = r.get("learning_rates") or {}
        vals = [f"{r[part].get(k, math.nan):.6g}" for k, _ in columns for part in ("metrics", "metrics_std")]
        w.writerow([m, DISPLAY.get(m, m), *vals, " ".join(map(str, r["seeds"])), lr.get("generator", ""),
                    lr.get("critic", ""), r["generator_steps"], r["training_batches"], r["batch_size"],
                    c.get("train", {}).get("samples", 0), c.get("test", {}).get("samples", 0), r["config"]])
    return buf.getvalue()


def model_overrides(record: dict[str, Any]) -> str:
    """The ``--model.*`` overrides of a run's CLI arguments, as one string."""
    args = record["cli_args"]
    pairs = [f"{args[i].removeprefix('--model.init_args.')} {args[i + 1]}" for i in range(0, len(args) - 1)
             if args[i].startswith("--model.")]
    return "; ".join(pairs) or "none"


def budget_line(results: dict[str, dict[str, Any]]) -> str:
    trained = [x for x in results.values() if x["task"] == "TrajectoryGAN"]
    r = results.get("scgan") or (trained or list(results.values()))[0]
    c = r["data_counts"]
    counts = ", ".join(f"{k} {c[k]['scenes']} scenes / {c[k]['samples']} samples" for k in ("train", "val", "test") if k in c)
    gan = r if r["task"] == "TrajectoryGAN" else (trained or [r])[0]
    return (f"Budget: {gan['generator_steps']} generator steps ({gan['training_batches']} training batches) per GAN, "
            f"the same number of batches for Social-LSTM; batch {r['batch_size']}. Mean over the seeds "
            f"(± sample standard deviation where there are several). "
            f"Data `{r['data_root']}`: {counts}. Metrics on the test split, 20 samples per actor; learning rates "
            f"picked on the validation split. Per-run records (exact command, counts, times, val and test metrics): "
            f"`runs/<model>.seed<S>.json`, the search trials `runs/search/`.\n\n"
            f"Overrides of the {gan['model']} config besides the budget: `{model_overrides(gan)}`.")


def write_tables(out: Path, results: dict[str, dict[str, Any]], tables: list[str]) -> None:
    parts = [f"# Paper tables: {out.name}\n", budget_line(results) + "\n"]
    for t in tables:
        title, models = TABLES[t]
        md = markdown_table(title, models, results)
        write_text(out / f"{t}.md", md)
        write_text(out / f"{t}.csv", csv_table(models, results))
        parts.append(md)
    checked = claims(results)
    parts.append("### The paper's claims (Tables I-III) and the diversity checks (test split, means over seeds)\n\n"
                 + claims_markdown(checked))
    write_text(out / "claims.json", json.dumps(checked, indent=2) + "\n")
    write_text(out / "tables.md", "\n".join(parts))


# The claims: ("rel", text, (model, column), op, factor, (model, column)): left op factor x right;
# ("abs", text, (model, column), op, bound): left op bound. The paper's figures (Tables I-III) and issue 24's.
ABLATIONS = ("scgan_1channel", "scgan_mnet", "scgan_no_scene")
CLAIMS: list[tuple[Any, ...]] = [
    ("rel", "SC-GAN ord_mean3_avg <= 0.56 x GAN-concat-scene's", ("scgan", "ord_mean3_avg"), "<=", 0.56,
     ("gan_concat_scene", "ord_mean3_avg")),
    ("rel", "SC-GAN orfp_mean3_avg <= 0.5 x GAN-concat-scene's", ("scgan", "orfp_mean3_avg"), "<=", 0.5,
     ("gan_concat_scene", "orfp_mean3_avg")),
    ("rel", "SC-GAN l2_min20_avg <= 1.1 x GAN-concat-scene's", ("scgan", "l2_min20_avg"), "<=", 1.1,
     ("gan_concat_scene", "l2_min20_avg")),
    ("rel", "SC-GAN l2_min20_avg <= 1.1 x SC-GAN-l2's", ("scgan", "l2_min20_avg"), "<=", 1.1, ("scgan_l2", "l2_min20_avg")),
    ("abs", "SC-GAN oracle_coverage20 >= 0.8", ("scgan", "oracle_coverage20"), ">=", 0.8),
    ("abs", "SC-GAN oracle_precision20 >= 0.8", ("scgan", "oracle_precision20"), ">=", 0.8),
    *(("rel", f"SC-GAN {col} < {DISPLAY[m]}'s (Table III)", ("scgan", col), "<", 1.0, (m, col))
      for m in ABLATIONS for col in ("l2_mean3_avg", "l2_min20_avg")),
    *(("rel", f"SC-GAN {col} < {DISPLAY[m]}'s (Table III)", ("scgan", col), "<", 1.0, (m, col))
      for m in ("scgan_mnet", "scgan_no_scene") for col in ("ord_mean3_avg", "orfp_mean3_avg")),
    ("rel", "SC-GAN-l2 l2_min20_avg <= 0.6 x its own l2_mean3_avg", ("scgan_l2", "l2_min20_avg"), "<=", 0.6,
     ("scgan_l2", "l2_mean3_avg")),
    *(("rel", f"{DISPLAY[m]} l2_min20_avg < constant velocity's", (m, "l2_min20_avg"), "<", 1.0,
       ("constant_velocity", "l2_min20_avg"))
      for m in ("gan_no_scene", "gan_concat_scene", "gan_lstm_no_scene", "gan_lstm_concat_scene", "scgan", "scgan_l2")),
]
OPS = {"<=": lambda a, b: a <= b, "<": lambda a, b: a < b, ">=": lambda a, b: a >= b}
RESAMPLES = 10_000  # bootstrap resamples of the test scenes per claim


def _scene_arrays(agg: dict[str, Any], column: str, scenes: list[str]) -> tuple[Any, Any]:
    """``[S, N]`` sums and counts of ``column`` per seed and scene (float64 tensors)."""
    import torch

    runs = [agg["seed_per_scene"][s] for s in agg["seeds"]]
    sums = torch.tensor([[r[n]["sums"][column] for n in scenes] for r in runs], dtype=torch.float64)
    counts = torch.tensor([[r[n]["counts"][column] for n in scenes] for r in runs], dtype=torch.float64)
    return sums, counts


def scene_interval(sides: list[tuple[dict[str, Any], str]], resamples: int = RESAMPLES,
                   seed: int = 0) -> tuple[list[float] | None, str]:
    """The 95% bootstrap interval over test scenes of the ratio of the seed means of ``sides`` (one side: its
    seed mean), ``sides`` = ``[(aggregated record, column), ...]`` (`scgan_zoo.metrics.functional.bootstrap`:
    one resample of the scenes for both sides and every seed); ``(None, why)`` where it cannot be computed."""
    from scgan_zoo.metrics.functional.bootstrap import bootstrap_ratio

    scene_sets = []
    for agg, column in sides:
        lacking = [s for s in agg["seeds"] if s not in agg.get("seed_per_scene", {})]
        if lacking:
            return None, f"no per-scene test records for {agg['model']} seed(s) {', '.join(map(str, lacking))} (written before they were kept)"
        for s in agg["seeds"]:
            per_scene = agg["seed_per_scene"][s]
            if any(column not in rec["sums"] for rec in per_scene.values()):
                return None, f"{agg['model']} seed {s} has no per-scene {column}"
            scene_sets.append(frozenset(per_scene))
    if len(set(scene_sets)) > 1:
        return None, "the runs were tested on different scenes"
    scenes = sorted(scene_sets[0])
    arrays = [a for agg, column in sides for a in _scene_arrays(agg, column, scenes)]
    _, low, high = bootstrap_ratio(*arrays, resamples=resamples, seed=seed)
    return [low, high], f"{len(scenes)} test scenes, {resamples} resamples"


def _seed_range(left: dict[str, Any], lcol: str, right: dict[str, Any] | None, rcol: str | None) -> list[float] | None:
    """The range over seeds of a claim's statistic: the left seed's value over the right seed's (every pair of
    seeds of two models; seed by seed within one model), or the left seeds' values alone."""
    lv = {s: m.get(lcol) for s, m in left["seed_metrics"].items()}
    if right is None:
        vals = [v for v in lv.values() if v is not None]
    else:
        rv = {s: m.get(rcol) for s, m in right["seed_metrics"].items()}
        pairs = [(a, b) for a in lv for b in rv] if right is not left else [(s, s) for s in lv]
        vals = [lv[a] / rv[b] for a, b in pairs if lv[a] is not None and rv[b]]
    return [min(vals), max(vals)] if vals else None


def claims(results: dict[str, dict[str, Any]], resamples: int = RESAMPLES) -> list[dict[str, Any]]:
    """The paper's claims (`CLAIMS`: Table I's against GAN-concat-scene, SC-GAN-l2's, the oracle's coverage and
    precision, Table III's ablations) and the diversity checks, on the means over seeds of ``results``.

    Each entry: the claim, the two sides (model, column, seed mean and sample std), the operator and factor (or
    the bound of a claim on one value), the ratio (or the value), whether it holds on the means (None when a
    side has not run), the seeds behind it and their spread (``seed_range``: the statistic's range over seeds),
    and ``interval``: its 95% bootstrap interval over the test scenes (`scene_interval`; None where the
    records have no per-scene results, ``interval_note`` says why) with ``interval_holds`` (True: the whole
    interval satisfies the claim, False: none of it, None: it straddles the bound or is missing).
    """
    def side(model: str, column: str) -> dict[str, Any]:
        r = results.get(model)
        value = r["metrics"].get(column) if r else None
        std = r["metrics_std"].get(column) if r and value is not None else None
        return {"model": model, "column": column, "value": value,
                "std": std if std is not None and math.isfinite(std) else None}

    def seeds(*models: str) -> str:
        return ", ".join(f"{m}: {len(results[m]['seeds'])}" for m in dict.fromkeys(models) if m in results) or "-"

    out = []
    for spec in CLAIMS:
        kind, text, (lm, lc), op = spec[:4]
        left = side(lm, lc)
        a = left["value"]
        if kind == "rel":
            factor, (rm, rc) = spec[4], spec[5]
            right = side(rm, rc)
            b = right["value"]
            stat = (a / b) if (a is not None and b) else None
            bound = factor
            entry: dict[str, Any] = {"claim": text, "left": left, "right": right, "op": op, "factor": factor,
                                     "ratio": stat}
            ran = a is not None and b is not None
            sides = [(results[lm], lc), (results[rm], rc)] if ran else []
            spread = _seed_range(results[lm], lc, results[rm], rc) if ran else None
        else:
            bound = spec[4]
            entry = {"claim": text, "left": left, "right": None, "op": op, "bound": bound, "value": a}
            stat, ran = a, a is not None
            sides = [(results[lm], lc)] if ran else []
            spread = _seed_range(results[lm], lc, None, None) if ran else None
        entry["holds"] = bool(OPS[op](stat, bound)) if ran and stat is not None else None
        entry["seeds"] = seeds(lm, spec[5][0]) if kind == "rel" else seeds(lm)
        entry["seed_range"] = spread
        sides_asked = [(lm, lc)] + ([spec[5]] if kind == "rel" else [])
        absent = [m for m, _ in sides_asked if m not in results]
        missing = [f"{m}'s records have no {c}" for m, c in sides_asked if m in results and c not in results[m]["metrics"]]
        why = f"not run: {', '.join(dict.fromkeys(absent))}" if absent else "; ".join(missing)
        entry["not_run"] = bool(absent)
        interval, note = scene_interval(sides, resamples) if ran else (None, why)
        entry["interval"], entry["interval_note"] = interval, note
        if interval is None or not all(math.isfinite(x) for x in interval):
            entry["interval_holds"] = None
        else:
            ok = [OPS[op](x, bound) for x in interval]
            entry["interval_holds"] = True if all(ok) else (False if not any(ok) else None)
        out.append(entry)
    return out


def claims_markdown(rows: list[dict[str, Any]]) -> str:
    """The claims as a Markdown table: each side's seed mean ± sample std, the ratio (or value) with its 95%
    bootstrap interval over test scenes and its range over seeds, and whether it holds ("not run": a side's
    model has no run; "no data": its records lack the column); why an interval is missing is listed below."""
    def fmt(v: float | None) -> str:
        return "n/a" if v is None else f"{v:.3f}"

    def pm(s: dict[str, Any] | None) -> str:
        if s is None:
            return "-"
        return fmt(s["value"]) + (f" ± {s['std']:.3f}" if s.get("std") is not None else "")

    lines = ["| claim | left | right | ratio or value | 95% interval over test scenes | range over seeds | holds | seeds |",
             "|---|---:|---:|---:|---|---|---|---|"]
    notes: list[str] = []
    for c in rows:
        holds = {True: "yes", False: "**no**", None: "not run" if c.get("not_run") else "no data"}[c["holds"]]
        stat = c["ratio"] if c["right"] is not None else c["value"]
        iv = c["interval"]
        if iv is not None:
            side = {True: "all holds", False: "none holds", None: "straddles"}[c["interval_holds"]]
            interval = f"[{iv[0]:.3f}, {iv[1]:.3f}] ({side})"
        elif c["holds"] is None:
            interval = "n/a"
        else:
            if c["interval_note"] not in notes:
                notes.append(c["interval_note"])
            interval = f"n/a ({notes.index(c['interval_note']) + 1})"
        r = c["seed_range"]
        spread = "-" if not r else (f"{r[0]:.3f}" if r[0] == r[1] else f"{r[0]:.3f} - {r[1]:.3f}")
        lines.append(f"| {c['claim']} | {pm(c['left'])} | {pm(c['right'])} | {fmt(stat)} | {interval} | {spread} | "
                     f"{holds} | {c['seeds']} |")
    if notes:
        lines += ["", "No interval: " + "; ".join(f"({i}) {n}" for i, n in enumerate(notes, 1)) + "."]
    return "\n".join(lines) + "\n"


def collect(out: Path) -> dict[str, dict[str, Any]]:
    """Every finished run under ``out/runs`` (this invocation's and earlier ones), aggregated per model."""
    by_model: dict[str, list[dict[str, Any]]] = {}
    for f in sorted((out / "runs").glob("*.seed*.json")):
        rec = json.loads(f.read_text())
        by_model.setdefault(rec["model"], []).append(rec)
    return {m: aggregate(recs) for m, recs in by_model.items()}
