"""benchmarks/paper_report.py: seed aggregation, CSV and Markdown layout, the claims (from run records)."""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

import pytest

from benchmarks import paper_report
from tests.benchmarks._records import record, scene_record


def test_mean_and_sample_std_over_seeds(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    runs.mkdir()
    for seed, l2 in enumerate((1.0, 2.0, 4.0)):
        (runs / f"scgan.seed{seed}.json").write_text(json.dumps(record("scgan", seed, l2)))
    (runs / "gan_no_scene.seed0.json").write_text(json.dumps(record("gan_no_scene", 0, 3.0)))
    results = paper_report.collect(tmp_path)
    agg = results["scgan"]
    assert agg["seeds"] == [0, 1, 2]
    assert agg["metrics"]["l2_mean3_avg"] == pytest.approx(7 / 3)
    assert agg["metrics_std"]["l2_mean3_avg"] == pytest.approx(math.sqrt(((1 - 7 / 3) ** 2 + (2 - 7 / 3) ** 2 + (4 - 7 / 3) ** 2) / 2))
    assert math.isnan(results["gan_no_scene"]["metrics_std"]["l2_mean3_avg"])
    rows = list(csv.DictReader(io.StringIO(paper_report.csv_table(["gan_no_scene", "scgan"], results))))
    assert [r["model"] for r in rows] == ["gan_no_scene", "scgan"]
    assert float(rows[1]["l2_mean3_avg"]) == pytest.approx(7 / 3, rel=1e-5) and rows[1]["seeds"] == "0 1 2"
    assert float(rows[1]["l2_mean3_avg_std"]) == pytest.approx(agg["metrics_std"]["l2_mean3_avg"], rel=1e-5)
    assert (rows[1]["generator_lr"], rows[1]["critic_lr"]) == ("0.0002", "0.0005")
    md = paper_report.markdown_table("T", ["constant_velocity", "scgan"], results)
    assert "2.333 ± 1.528" in md and "| Constant velocity | n/a" in md


def test_every_table_has_the_constant_velocity_row() -> None:
    assert all(models[0] == "constant_velocity" for _, models in paper_report.TABLES.values())


def _results(values: dict[str, dict[str, float]]) -> dict:
    """Aggregated one-seed results whose metrics are ``values`` (the other columns 1.0)."""
    out = {}
    for m, cols in values.items():
        rec = record(m, 0, 1.0)
        rec["metrics"].update(cols)
        out[m] = paper_report.aggregate([rec])
    return out


def test_claims_hold_fail_or_have_not_run() -> None:
    results = _results({
        "scgan": {"ord_mean3_avg": 0.05, "orfp_mean3_avg": 4.0, "l2_min20_avg": 1.0, "l2_mean3_avg": 1.5,
                  "oracle_coverage20": 0.85, "oracle_precision20": 0.7},
        "gan_concat_scene": {"ord_mean3_avg": 0.1, "orfp_mean3_avg": 7.0, "l2_min20_avg": 0.95},
        "scgan_mnet": {"l2_mean3_avg": 1.6, "l2_min20_avg": 1.0, "ord_mean3_avg": 0.04, "orfp_mean3_avg": 5.0},
        "constant_velocity": {"l2_min20_avg": 2.0},
    })
    rows = {c["claim"]: c for c in paper_report.claims(results)}
    ord_claim = rows["SC-GAN ord_mean3_avg <= 0.56 x GAN-concat-scene's"]
    assert ord_claim["holds"] is True and ord_claim["ratio"] == pytest.approx(0.5)
    assert rows["SC-GAN orfp_mean3_avg <= 0.5 x GAN-concat-scene's"]["holds"] is False  # 4 / 7 = 0.571
    assert rows["SC-GAN l2_min20_avg <= 1.1 x GAN-concat-scene's"]["holds"] is True  # 1.053
    assert rows["SC-GAN l2_min20_avg <= 1.1 x SC-GAN-l2's"]["holds"] is None  # SC-GAN-l2 has not run
    coverage, precision = rows["SC-GAN oracle_coverage20 >= 0.8"], rows["SC-GAN oracle_precision20 >= 0.8"]
    assert (coverage["holds"], coverage["value"], coverage["right"]) == (True, 0.85, None)
    assert precision["holds"] is False
    # Table III: every ablation worse than SC-GAN on l2 (strictly: an equal min@20 does not hold), MNet and
    # no-scene also on ORD and ORFP; SC-GAN-1channel and SC-GAN-no-scene have not run
    assert rows["SC-GAN l2_mean3_avg < SC-GAN-MNet's (Table III)"]["holds"] is True
    assert rows["SC-GAN l2_min20_avg < SC-GAN-MNet's (Table III)"]["holds"] is False
    assert rows["SC-GAN ord_mean3_avg < SC-GAN-MNet's (Table III)"]["holds"] is False
    assert rows["SC-GAN orfp_mean3_avg < SC-GAN-MNet's (Table III)"]["holds"] is True
    assert not any("SC-GAN-1channel's" in c and ("ord" in c or "orfp" in c) for c in rows)  # l2 only, as the paper
    assert {rows[c]["holds"] for c in rows if "1channel" in c or "no-scene's" in c} == {None}
    assert rows["GAN-concat-scene l2_min20_avg < constant velocity's"]["holds"] is True
    assert rows["SC-GAN-l2 l2_min20_avg <= 0.6 x its own l2_mean3_avg"]["holds"] is None
    assert all(c["interval"] is None for c in rows.values())  # no per-scene records
    assert rows["SC-GAN l2_min20_avg <= 1.1 x SC-GAN-l2's"]["interval_note"] == "not run: scgan_l2"
    md = paper_report.claims_markdown(list(rows.values()))
    assert "not run" in md and "**no**" in md
    # SC-GAN run on data without the oracle: its claims have no data (not "not run")
    del results["scgan"]["metrics"]["oracle_coverage20"]
    coverage = next(c for c in paper_report.claims(results) if c["claim"] == "SC-GAN oracle_coverage20 >= 0.8")
    assert coverage["holds"] is None and not coverage["not_run"]
    assert coverage["interval_note"] == "scgan's records have no oracle_coverage20"
    assert "| no data |" in paper_report.claims_markdown([coverage])
    assert "No interval: (1) no per-scene test records for scgan seed(s) 0 (written before they were kept)" in md


def test_claims_intervals_resample_the_test_scenes_of_every_seed(tmp_path: Path) -> None:
    import torch

    from scgan_zoo.metrics.functional.bootstrap import bootstrap_ratio

    runs = tmp_path / "runs"
    runs.mkdir()
    scenes = [f"s{i}" for i in range(6)]
    ords = {("scgan", s): [0.05 + 0.01 * i + 0.003 * s for i in range(6)] for s in range(3)}
    ords |= {("gan_concat_scene", s): [0.1 + 0.02 * ((i * 5) % 6) + 0.01 * s for i in range(6)] for s in range(3)}
    counts = {n: 5 + 3 * i for i, n in enumerate(scenes)}
    for (m, s), vals in ords.items():
        rec = record(m, s, 1.0)
        order = scenes[::-1] if s % 2 else scenes  # the scenes' order in a record does not matter
        rec["metrics"]["ord_mean3_avg"] = sum(v * counts[n] for v, n in zip(vals, scenes, strict=True)) / sum(counts.values())
        rec["test_per_scene"] = scene_record({n: {"ord_mean3_avg": vals[scenes.index(n)]} for n in order}, counts)
        (runs / f"{m}.seed{s}.json").write_text(json.dumps(rec))
    results = paper_report.collect(tmp_path)
    row = next(c for c in paper_report.claims(results) if c["claim"].startswith("SC-GAN ord_mean3_avg"))
    def arrays(m):
        sums = torch.tensor([[ords[(m, s)][i] * counts[n] for i, n in enumerate(scenes)] for s in range(3)],
                            dtype=torch.float64)
        return sums, torch.tensor([[float(counts[n]) for n in scenes]] * 3, dtype=torch.float64)
    value, low, high = bootstrap_ratio(*arrays("scgan"), *arrays("gan_concat_scene"), resamples=paper_report.RESAMPLES)
    assert row["ratio"] == pytest.approx(value, rel=1e-9)
    assert row["interval"] == pytest.approx([low, high], rel=1e-9) and low < row["ratio"] < high
    assert row["interval_note"] == f"6 test scenes, {paper_report.RESAMPLES} resamples"
    assert row["interval_holds"] == (True if high <= 0.56 else (False if low > 0.56 else None))
    seed_value = {k: sum(v * counts[n] for v, n in zip(vals, scenes, strict=True)) / sum(counts.values()) for k, vals in ords.items()}
    pairs = [seed_value[("scgan", a)] / seed_value[("gan_concat_scene", b)] for a in range(3) for b in range(3)]
    assert row["seed_range"] == pytest.approx([min(pairs), max(pairs)])  # every pair of seeds' ratio
    assert row["left"]["std"] == pytest.approx(results["scgan"]["metrics_std"]["ord_mean3_avg"])
    md = paper_report.claims_markdown([row])
    assert f"[{low:.3f}, {high:.3f}]" in md
    # a seed recorded before per-scene results were kept: no interval, and the table says why
    old = json.loads((runs / "gan_concat_scene.seed2.json").read_text())
    del old["test_per_scene"]
    (runs / "gan_concat_scene.seed2.json").write_text(json.dumps(old))
    row = next(c for c in paper_report.claims(paper_report.collect(tmp_path)) if c["claim"].startswith("SC-GAN ord"))
    assert row["interval"] is None and row["holds"] is not None
    assert "gan_concat_scene seed(s) 2 " in row["interval_note"]


def test_identical_scenes_give_an_interval_on_the_bound_side() -> None:
    results = {}
    for m, v in (("scgan", 0.9), ("scgan_no_scene", 1.0)):
        rec = record(m, 0, v)
        rec["test_per_scene"] = scene_record({f"s{i}": {"l2_mean3_avg": v} for i in range(4)})
        results[m] = paper_report.aggregate([rec])
    row = next(c for c in paper_report.claims(results) if c["claim"] == "SC-GAN l2_mean3_avg < SC-GAN-no-scene's (Table III)")
    assert row["interval"] == pytest.approx([0.9, 0.9]) and row["interval_holds"] is True


def test_the_oracle_columns_appear_where_a_record_has_them() -> None:
    plain = {m: paper_report.aggregate([record(m, 0, 1.0)]) for m in ("constant_velocity", "scgan")}
    with_oracle = dict(plain)
    rec = record("scgan", 0, 1.0)
    rec["metrics"].update({k: 0.5 for k, _ in paper_report.ORACLE_COLUMNS})
    with_oracle["scgan"] = paper_report.aggregate([rec])
    md = paper_report.markdown_table("T", ["constant_velocity", "scgan"], with_oracle)
    assert "oracle coverage@20" in md and md.count("0.500") == len(paper_report.ORACLE_COLUMNS)
    cv_row = next(line for line in md.splitlines() if line.startswith("| Constant velocity |"))
    cells = [c.strip() for c in cv_row.strip("|").split("|")]
    n = len(paper_report.ORACLE_COLUMNS)
    assert cells[-2 - n : -2] == ["n/a"] * n  # a record without them (constant velocity here has the l2 columns)
    header = next(csv.reader(io.StringIO(paper_report.csv_table(["scgan"], with_oracle))))
    assert "oracle_coverage20" in header and "oracle_coverage20_std" in header
    assert "oracle" not in paper_report.markdown_table("T", ["constant_velocity", "scgan"], plain)
