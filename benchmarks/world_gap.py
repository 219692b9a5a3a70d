"""The synthetic world against real traffic: the same statistics of the samples the models see (issue 27, item 1).

    nice python -m benchmarks.world_gap            # ~2-3 min on one thread; writes benchmarks/results/world_gap/

Both sides are built by the zoo's own converters at the zoo's CPU geometry (64 x 64 rasters at 1 m/px, origin
(10, 32); drivable distance field 150 x 100 at 1 m; the paper's time layout), i.e. with the `SampleConfig`, scene
loaders, `eligible_targets` and `SampleBuilder` that ``data synth`` and ``data av2`` run for each shard (with
the drivable region of every sample, which ``data av2`` writes into val/test):

* **synthetic**: ``data synth --scenes 48 --seed 0 --time_stride 10`` (the dataset the zoo's synthetic
  checkpoints were trained and tested on, all three splits), the world's default config unless ``--world``;
* **av2**: the shared Argoverse 2 sample (``$SCGAN_ZOO_AV2_SAMPLE``, default ``../shared/data/argoverse2/sample``;
  every moving vehicle at every step, as ``data av2``), together and per scenario (the first 8 characters
  of its id).

Per group: the target's speed, acceleration, yaw rate and path curvature, the shares of stationary and queued
targets and of turns, the WOMD manoeuvre mix (`scgan_zoo.metrics.functional.manoeuvres`), neighbours per
target, the map's lane widths and lane curvatures, the zoo's constant velocity (ADE/FDE per sample, its ORFP on
the samples' drivable regions by the exact path, and how often the ground truth itself is off its region), and
the rasters' drivable / centreline / crosswalk pixel shares and the drivable regions' sizes and shapes
(`scgan_zoo.data.statistics` has every rule), and the zoo's synthetic vehicle checkpoints on both sides (their
ORFP overall, by the target's speed and by manoeuvre; ``--models`` with no name skips them). Outputs, one pair
per world version (`scgan_zoo.sources.synthetic.WORLD_VERSION`) and world overrides (`result_name`):
``world_gap.v<V>[.<overrides>].json`` (everything) and ``table.v<V>[.<overrides>].md``.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from benchmarks.common import REPO, environment, utc_now, write_text
from scgan_zoo.data.build import Av2DatasetConfig, Av2SceneLoader, SynthDatasetConfig, SyntheticSceneLoader, av2_splits
from scgan_zoo.data.codec import decode_sample, encode_sample
from scgan_zoo.data.samples import SampleBuilder, eligible_targets
from scgan_zoo.data.stream import collate
from scgan_zoo.data.statistics import (
    future_kinematics,
    lane_curvatures,
    lane_widths,
    neighbour_counts,
    queued,
    raster_shares,
    region_shape,
    share,
    summary,
)
from scgan_zoo.geometry import A, HEADING_RATE, V
from scgan_zoo.metrics.functional.manoeuvres import MANOEUVRES, classify_manoeuvres
from scgan_zoo.metrics.functional.regions import exact_offroad_distance
from scgan_zoo.models.constant_velocity import extrapolate, future_times
from scgan_zoo.scene import Scene
from scgan_zoo.models.registry import create_model
from scgan_zoo.schema import TRAINING_KEYS, SampleConfig

GEOMETRY = dict(raster_height=64, raster_width=64, raster_resolution=1.0, raster_origin=(10, 32),
                field_height=150, field_width=100, field_resolution=1.0, field_origin=(50, 50))
"""The zoo's CPU sample geometry (the synthetic and Argoverse 2 checkpoints' data)."""
DEFAULT_AV2 = Path(os.environ.get("SCGAN_ZOO_AV2_SAMPLE", REPO.parent / "shared" / "data" / "argoverse2" / "sample"))
STATIONARY = 0.5  # m/s at t_c
TURN = np.pi / 6  # |final heading| above this: a turn within the future (30 degrees in 4 s)
CURVED_LANE = 0.01  # 1/m: a lane whose mean curvature is above this bends (radius below 100 m)
TURN_CLASSES = ("left_turn", "right_turn", "left_u_turn", "right_u_turn")
MODELS = ("scgan.synthetic_2000steps", "scgan.l2_synthetic_2000steps", "gan_concat_scene.synthetic_2000steps",
          "scgan.l2_synthetic_world3")
"""The zoo's vehicle checkpoints trained on the synthetic world (the issue's table), run on both sides."""


def scene_record(scene: Scene, config: SampleConfig, time_stride: int) -> dict[str, Any]:
    """Every sample of ``scene`` as the converters build it (with its drivable region), reduced to the arrays the
    statistics read, and the scene's lane statistics."""
    builder = SampleBuilder(scene, config)
    keys = ("history", "history_valid", "future", "future_valid", "neighbors", "neighbors_valid")
    rows: dict[str, list[Any]] = {k: [] for k in (*keys, "raster", "region", "region_shape", "status")}
    for actor, t in eligible_targets(scene, config, time_stride):
        s = builder.build(actor, t, metric_data=True)
        rows.setdefault("decoded", []).append(decode_sample(encode_sample(s), TRAINING_KEYS))  # what a model reads
        for k in keys:
            rows[k].append(s[k])
        rows["raster"].append(raster_shares(s["raster"]))
        rows["region"].append(s["drivable"])
        rows["region_shape"].append(region_shape(s["drivable"]))
        rows["status"].append(s["meta"]["drivable_status"])
    record: dict[str, Any] = {k: np.stack(rows[k]) if rows[k] else None for k in keys}
    record.update(samples=len(rows["history"]), region=rows["region"], status=rows["status"],
                  decoded=rows.get("decoded", []),
                  raster={k: np.array([r[k] for r in rows["raster"]]) for k in ("drivable", "centreline", "crosswalk")},
                  region_shape={k: np.array([r[k] for r in rows["region_shape"]])
                                for k in ("area", "ahead", "behind", "left", "right", "parts")},
                  lane_widths=lane_widths(scene.map), lane_curvatures=lane_curvatures(scene.map),
                  connector_curvatures=lane_curvatures(scene.map, intersection=True),
                  lanes=len(scene.map.lanes))
    return record


def merge(records: list[dict[str, Any]]) -> dict[str, Any]:
    """The records of several scenes as one (samples concatenated)."""
    records = [r for r in records if r["samples"]]
    out: dict[str, Any] = {"samples": sum(r["samples"] for r in records), "scenes": len(records)}
    for k in ("history", "history_valid", "future", "future_valid", "neighbors", "neighbors_valid",
              "lane_widths", "lane_curvatures", "connector_curvatures"):
        out[k] = np.concatenate([r[k] for r in records])
    for k in ("region", "status", "decoded"):
        out[k] = [x for r in records for x in r[k]]
    for k in ("raster", "region_shape"):
        out[k] = {f: np.concatenate([r[k][f] for r in records]) for f in records[0][k]}
    out["lanes"] = sum(r["lanes"] for r in records)
    return out


def _pct(x: float | None) -> float | None:
    return None if x is None else 100.0 * x


def group_statistics(rec: dict[str, Any], config: SampleConfig) -> dict[str, Any]:
    """The statistics of one group of samples (see the module docstring)."""
    layout = config.time_layout
    history, future = rec["history"], rec["future"]
    full = rec["future_valid"].all(axis=1)  # the converters only write such samples; kept explicit
    kin = future_kinematics(future[full], layout.future_dt)
    speed = history[:, -1, V]
    h, hv = torch.from_numpy(history).double(), torch.from_numpy(rec["history_valid"])
    f, fv = torch.from_numpy(future).double(), torch.from_numpy(rec["future_valid"])
    classes = classify_manoeuvres(h, f, fv, layout.future_dt).numpy()
    cv = extrapolate(h, hv, future_times(layout.future_steps, layout.future_dt).double(), layout.history_dt)
    err = torch.linalg.vector_norm(cv - f, dim=-1).numpy()  # [N, T]
    ade = np.where(rec["future_valid"], err, np.nan)
    d_pred, nonempty = exact_offroad_distance(cv, rec["region"])
    d_gt, _ = exact_offroad_distance(f, rec["region"])
    on = (nonempty[:, None] & (d_gt <= 0) & fv).numpy()  # pairs whose ground truth is on its region
    off = on & (d_pred > 0).numpy()
    turning = np.isin(classes, [MANOEUVRES.index(c) for c in TURN_CLASSES])

    slow = speed < 2.0
    counts = neighbour_counts(rec["neighbors"], rec["neighbors_valid"])
    statuses = {s: rec["status"].count(s) / len(rec["status"]) for s in sorted(set(rec["status"]))}
    shape = rec["region_shape"]
    return {
        "samples": rec["samples"], "scenes": rec["scenes"],
        "speed": summary(speed),
        "stationary_share": share(speed < STATIONARY),
        "slow_share": share(slow),
        "queued_share": share(queued(history, rec["neighbors"], rec["neighbors_valid"])),
        "acceleration_future": summary(kin["accelerations"]),
        "acceleration_state": summary(history[:, -1, A]),
        "abs_yaw_rate_future": summary(np.abs(kin["yaw_rates"])),
        "abs_yaw_rate_state": summary(np.abs(history[:, -1, HEADING_RATE])),
        "abs_path_curvature": summary(np.abs(kin["curvatures"])),
        "turn_share": share(np.abs(np.nan_to_num(kin["final_heading"])) > TURN),
        "manoeuvres": {name: share(classes == i) for i, name in enumerate(MANOEUVRES)},
        "unclassified": int((classes < 0).sum()),
        "neighbours": summary(counts),
        "neighbours_at_cap_share": share(counts >= config.max_neighbors),
        "neighbours_within_20m": summary(neighbour_counts(rec["neighbors"], rec["neighbors_valid"], radius=20.0)),
        "lanes": rec["lanes"],
        "lane_width": summary(rec["lane_widths"]),
        "lane_curvature": summary(rec["lane_curvatures"]),
        "curved_lane_share": share(rec["lane_curvatures"] > CURVED_LANE),
        "intersection_lane_curvature": summary(rec["connector_curvatures"]),
        "constant_velocity": {
            "ade": summary(np.nanmean(ade, axis=1)),
            "fde": summary(err[:, -1]),
            "orfp_avg": _orfp(on, off, np.ones(len(on), dtype=bool)),
            "orfp_avg_turning": _orfp(on, off, turning),
            "orfp_avg_not_turning": _orfp(on, off, ~turning),
            "orfp_avg_slow_targets": _orfp(on, off, slow),
            "orfp_avg_moving_targets": _orfp(on, off, ~slow),
        },
        "ground_truth_offroad_share": float(((d_gt > 0) & fv).sum() / (fv & nonempty[:, None]).sum()),
        "raster": {
            "drivable_share": summary(rec["raster"]["drivable"]),
            "centreline_share": summary(rec["raster"]["centreline"]),
            "crosswalk_share": summary(rec["raster"]["crosswalk"]),
            "no_centreline_share": share(rec["raster"]["centreline"] == 0),
            "centreline_per_drivable": float(rec["raster"]["centreline"].sum() / max(rec["raster"]["drivable"].sum(), 1e-12)),
        },
        "region": {
            **{k: summary(shape[k]) for k in ("area", "ahead", "behind", "left", "right")},
            "multi_part_share": share(shape["parts"] > 1),
            "empty_share": share(shape["parts"] == 0),
            "status": statuses,
        },
    }


def _orfp(on: np.ndarray, off: np.ndarray, mask: np.ndarray) -> float | None:
    """ORFP (%) over the pairs of the samples in ``mask``: ``on`` / ``off`` ``[N, ...]`` pair flags."""
    pairs = on[mask].sum()
    return float(100.0 * off[mask].sum() / pairs) if pairs else None


@torch.no_grad()
def model_statistics(name: str, rec: dict[str, Any], config: SampleConfig, num_samples: int = 3,
                     seed: int = 0, batch_size: int = 256) -> dict[str, Any]:
    """A zoo checkpoint's ``num_samples`` trajectories per sample (mean@3, as the paper's columns): l2 ADE, ORFP
    (exact, avg) overall, by the target's speed, by the ground truth's manoeuvre and by each sample's own, and
    how often its samples turn against how often the ground truth does, and how far its samples and the ground
    truth of slow targets (< 2 m/s at t_c) end up (metres from the actor at 4 s)."""
    layout = config.time_layout
    model = create_model(name, pretrained=True).eval()
    torch.manual_seed(seed)
    preds = torch.cat([model.sample(collate(rec["decoded"][i:i + batch_size]).to_float(), num_samples).double()
                       for i in range(0, rec["samples"], batch_size)])  # [N, K, T, 2]
    N, K, T, _ = preds.shape
    f, fv = torch.from_numpy(rec["future"]).double(), torch.from_numpy(rec["future_valid"])
    h = torch.from_numpy(rec["history"]).double()
    d_pred, nonempty = exact_offroad_distance(preds.reshape(N, K * T, 2), rec["region"])
    d_gt, _ = exact_offroad_distance(f, rec["region"])
    on = (nonempty[:, None] & (d_gt <= 0) & fv).numpy()[:, None, :].repeat(K, axis=1)  # [N, K, T]
    off = on & (d_pred.reshape(N, K, T) > 0).numpy()
    turn_ids = [MANOEUVRES.index(c) for c in TURN_CLASSES]
    truth_turns = np.isin(classify_manoeuvres(h, f, fv, layout.future_dt).numpy(), turn_ids)  # [N]
    own = classify_manoeuvres(h.repeat_interleave(K, 0), preds.reshape(N * K, T, 2), fv.repeat_interleave(K, 0),
                              layout.future_dt).numpy().reshape(N, K)
    own_turns = np.isin(own, turn_ids)
    slow = rec["history"][:, -1, V] < 2.0
    flat_on, flat_off = on.reshape(N * K, T), off.reshape(N * K, T)
    err = torch.linalg.vector_norm(preds - f[:, None], dim=-1).mean(-1).mean(-1)  # [N]
    return {
        "samples_per_actor": K, "seed": seed,
        "l2_mean3_ade": float(err.mean()),
        "orfp_avg": _orfp(on, off, np.ones(N, dtype=bool)),
        "orfp_avg_slow_targets": _orfp(on, off, slow), "orfp_avg_moving_targets": _orfp(on, off, ~slow),
        "orfp_avg_truth_turning": _orfp(on, off, truth_turns), "orfp_avg_truth_not_turning": _orfp(on, off, ~truth_turns),
        "orfp_avg_own_turning": _orfp(flat_on, flat_off, own_turns.ravel()),
        "orfp_avg_own_not_turning": _orfp(flat_on, flat_off, ~own_turns.ravel()),
        "own_turn_share": share(own_turns), "truth_turn_share": share(truth_turns),
        "own_turns_where_truth_does_not": share(own_turns[~truth_turns]),
        "off_pairs_from_own_turns_share": float(flat_off[own_turns.ravel()].sum() / max(flat_off.sum(), 1)),
        "off_pairs_from_slow_targets_share": float(off[slow].sum() / max(off.sum(), 1)),
        "slow_targets_own_final_distance": summary(torch.linalg.vector_norm(preds[slow][:, :, -1], dim=-1).numpy()),
        "slow_targets_truth_final_distance": summary(torch.linalg.vector_norm(f[slow][:, -1], dim=-1).numpy()),
    }


def synthetic_records(scenes: int, seed: int, time_stride: int, world: dict[str, Any]) -> tuple[list[dict], SampleConfig, dict]:
    cfg = SynthDatasetConfig(scenes=scenes, seed=seed, time_stride=time_stride, world=world, oracle_futures=0, **GEOMETRY)
    sc, load = cfg.sample_config(), SyntheticSceneLoader(seed, world)
    info = {"command": f"data synth --scenes {scenes} --seed {seed} --time_stride {time_stride} (+ the CPU geometry)",
            "world_version": cfg.source_info()["world_version"], "world": world}
    return [scene_record(load(i), sc, time_stride) for i in range(scenes)], sc, info


def av2_records(root: Path, time_stride: int) -> tuple[dict[str, dict], SampleConfig, dict]:
    cfg = Av2DatasetConfig(split="hash", time_stride=time_stride, **GEOMETRY)
    sc, load = cfg.sample_config(), Av2SceneLoader()
    paths = sorted(p for split in av2_splits(root, cfg).values() for p in split)
    records = {Path(p).parent.name[:8]: scene_record(load(p)[0], sc, time_stride) for p in paths}
    info = {"command": f"data av2 --root {root} --split hash --time_stride {time_stride} (+ the CPU geometry)",
            "scenarios": [Path(p).parent.name for p in paths]}
    return records, sc, info


# ---------------------------------------------------------------------------------------------- the table
def _f(x: float | None, fmt: str = ".2f") -> str:
    return "-" if x is None else format(x, fmt)


def _p(s: dict[str, Any], fmt: str = ".2f") -> str:
    return f"{_f(s['p10'], fmt)} / {_f(s['p50'], fmt)} / {_f(s['p90'], fmt)}"


ROWS: list[tuple[str, Any]] = [
    ("samples (scenes)", lambda g: f"{g['samples']} ({g['scenes']})"),
    ("speed p10 / p50 / p90 (m/s)", lambda g: _p(g["speed"])),
    ("stationary (< 0.5 m/s) %", lambda g: _f(_pct(g["stationary_share"]), ".1f")),
    ("slow (< 2 m/s) %", lambda g: _f(_pct(g["slow_share"]), ".1f")),
    ("queued behind a slow actor %", lambda g: _f(_pct(g["queued_share"]), ".1f")),
    ("acceleration, future p10 / p50 / p90 (m/s^2)", lambda g: _p(g["acceleration_future"])),
    ("acceleration, state at t_c p10 / p50 / p90 (m/s^2)", lambda g: _p(g["acceleration_state"])),
    ("abs yaw rate, future p50 / p90 (rad/s)",
     lambda g: f"{_f(g['abs_yaw_rate_future']['p50'], '.3f')} / {_f(g['abs_yaw_rate_future']['p90'], '.3f')}"),
    ("abs path curvature p50 / p90 (1/m)",
     lambda g: f"{_f(g['abs_path_curvature']['p50'], '.4f')} / {_f(g['abs_path_curvature']['p90'], '.4f')}"),
    ("turn > 30 deg within 4 s %", lambda g: _f(_pct(g["turn_share"]), ".1f")),
    *[(f"WOMD {name} %", (lambda n: lambda g: _f(_pct(g["manoeuvres"][n]), ".1f"))(name)) for name in MANOEUVRES],
    ("neighbours p10 / p50 / p90 (cap 16, 50 m)", lambda g: _p(g["neighbours"], ".0f")),
    ("neighbours within 20 m p50 / p90",
     lambda g: f"{_f(g['neighbours_within_20m']['p50'], '.0f')} / {_f(g['neighbours_within_20m']['p90'], '.0f')}"),
    ("lane width p10 / p50 / p90 (m)", lambda g: _p(g["lane_width"])),
    ("lane curvature p50 / p90 (1/m)",
     lambda g: f"{_f(g['lane_curvature']['p50'], '.4f')} / {_f(g['lane_curvature']['p90'], '.4f')}"),
    ("curved lanes (> 0.01 1/m) %", lambda g: _f(_pct(g["curved_lane_share"]), ".1f")),
    ("constant velocity ADE p50 / p90 / mean (m)",
     lambda g: f"{_f(g['constant_velocity']['ade']['p50'])} / {_f(g['constant_velocity']['ade']['p90'])} / "
               f"{_f(g['constant_velocity']['ade']['mean'])}"),
    ("constant velocity FDE p50 / p90 / mean (m)",
     lambda g: f"{_f(g['constant_velocity']['fde']['p50'])} / {_f(g['constant_velocity']['fde']['p90'])} / "
               f"{_f(g['constant_velocity']['fde']['mean'])}"),
    ("constant velocity ORFP avg % (all / turning / not)",
     lambda g: " / ".join(_f(g["constant_velocity"][k], ".1f") for k in ("orfp_avg", "orfp_avg_turning", "orfp_avg_not_turning"))),
    ("ground truth off its region %", lambda g: _f(_pct(g["ground_truth_offroad_share"]), ".1f")),
    ("raster drivable px p10 / p50 / p90 %",
     lambda g: " / ".join(_f(_pct(g["raster"]["drivable_share"][p]), ".1f") for p in ("p10", "p50", "p90"))),
    ("raster centreline px p10 / p50 / p90 %",
     lambda g: " / ".join(_f(_pct(g["raster"]["centreline_share"][p]), ".1f") for p in ("p10", "p50", "p90"))),
    ("rasters without a centreline px %", lambda g: _f(_pct(g["raster"]["no_centreline_share"]), ".1f")),
    ("centreline px per drivable px %", lambda g: _f(_pct(g["raster"]["centreline_per_drivable"]), ".1f")),
    ("raster crosswalk px mean %", lambda g: _f(_pct(g["raster"]["crosswalk_share"]["mean"]), ".2f")),
    ("region area p10 / p50 / p90 (m^2)", lambda g: _p(g["region"]["area"], ".0f")),
    ("region reach ahead p10 / p50 / p90 (m)", lambda g: _p(g["region"]["ahead"], ".1f")),
    ("region width left + right p50 (m)",
     lambda g: _f(g["region"]["left"]["p50"] + g["region"]["right"]["p50"], ".1f")),
    ("regions in several parts %", lambda g: _f(_pct(g["region"]["multi_part_share"]), ".1f")),
    ("regions from the lane graph %", lambda g: _f(_pct(g["region"]["status"].get("lane_graph", 0.0)), ".1f")),
]


MODEL_ROWS: list[tuple[str, str]] = [
    ("l2 mean@3 ADE (m)", "l2_mean3_ade"),
    ("ORFP mean@3 avg %", "orfp_avg"),
    ("ORFP, slow targets (< 2 m/s) %", "orfp_avg_slow_targets"),
    ("ORFP, moving targets %", "orfp_avg_moving_targets"),
    ("ORFP, ground truth turns %", "orfp_avg_truth_turning"),
    ("ORFP, ground truth does not turn %", "orfp_avg_truth_not_turning"),
    ("ORFP of its turning samples %", "orfp_avg_own_turning"),
    ("ORFP of its other samples %", "orfp_avg_own_not_turning"),
    ("its samples that turn %", "own_turn_share"),
    ("ground truths that turn %", "truth_turn_share"),
    ("its samples that turn where the truth does not %", "own_turns_where_truth_does_not"),
    ("off-road pairs from its turning samples %", "off_pairs_from_own_turns_share"),
    ("off-road pairs from slow targets %", "off_pairs_from_slow_targets_share"),
]
SHARES = {"own_turn_share", "truth_turn_share", "own_turns_where_truth_does_not", "off_pairs_from_own_turns_share",
          "off_pairs_from_slow_targets_share"}


def table(results: dict[str, Any]) -> str:
    groups = results["statistics"]
    head = ["statistic", *groups]
    lines = ["| " + " | ".join(head) + " |", "|---|" + "---:|" * len(groups)]
    lines += ["| " + " | ".join([label, *(fn(g) for g in groups.values())]) + " |" for label, fn in ROWS]
    cv = {g: v["constant_velocity"] for g, v in groups.items()}
    for name, per_group in results.get("models", {}).items():
        lines += [f"| **{name}** (3 samples per target, seed 0) |" + " |" * len(groups)]
        for label, key in MODEL_ROWS:
            vals = [_f(_pct(v[key]) if key in SHARES else v[key], ".2f" if key == "l2_mean3_ade" else ".1f")
                    for v in per_group.values()]
            lines.append("| " + " | ".join([label, *vals]) + " |")
        lines.append("| slow targets: distance at 4 s p50 / p90, its samples vs the truth (m) | " + " | ".join(
            f"{_f(v['slow_targets_own_final_distance']['p50'], '.1f')} / {_f(v['slow_targets_own_final_distance']['p90'], '.1f')}"
            f" vs {_f(v['slow_targets_truth_final_distance']['p50'], '.1f')} / {_f(v['slow_targets_truth_final_distance']['p90'], '.1f')}"
            for v in per_group.values()) + " |")
    if results.get("models"):
        lines.append("| constant velocity: ORFP, slow / moving targets % |" + "".join(
            f" {_f(c['orfp_avg_slow_targets'], '.1f')} / {_f(c['orfp_avg_moving_targets'], '.1f')} |" for c in cv.values()))
    return "\n".join(lines) + "\n"


def result_name(world_version: int, world: dict[str, Any]) -> str:
    """``v<world version>``, then the world overrides (``v2.red_light_probability-0.5``): one result per world,
    so the gap before and after a change of the world, or with an option on, sit side by side."""
    parts = [f"v{world_version}"] + [f"{k}-{json.dumps(v).replace(' ', '')}" for k, v in sorted(world.items())]
    return ".".join(parts).replace("/", "_").replace('"', "")


def run(opts: argparse.Namespace) -> dict[str, Any]:
    torch.set_num_threads(opts.threads)
    t0 = time.perf_counter()
    synth, sc, synth_info = synthetic_records(opts.synth_scenes, opts.synth_seed, opts.synth_stride, json.loads(opts.world))
    t1 = time.perf_counter()
    av2, av2_sc, av2_info = av2_records(opts.av2_root, opts.av2_stride)
    if av2_sc != sc:
        raise AssertionError("the synthetic and Argoverse 2 samples must share one sample config")
    t2 = time.perf_counter()
    groups = {"synthetic": merge(synth), "av2": merge(list(av2.values())),
              **{f"av2 {k}": merge([r]) for k, r in av2.items()}}
    stats = {name: group_statistics(rec, sc) for name, rec in groups.items()}
    t3 = time.perf_counter()
    models = {m: {name: model_statistics(m, rec, sc) for name, rec in groups.items()} for m in opts.models}
    results = {
        "what": "the synthetic world against the shared Argoverse 2 sample, samples as the zoo's converters build them",
        "finished_utc": utc_now(), "environment": environment(), "geometry": dict(GEOMETRY, raster_origin=list(GEOMETRY["raster_origin"]),
                                                                              field_origin=list(GEOMETRY["field_origin"])),
        "time_layout": sc.time_layout.to_dict(), "datasets": {"synthetic": synth_info, "av2": av2_info},
        "thresholds": {"stationary_mps": STATIONARY, "turn_rad": TURN, "curved_lane_per_m": CURVED_LANE,
                       "turn_classes": list(TURN_CLASSES)},
        "seconds": {"synthetic_samples": round(t1 - t0, 1), "av2_samples": round(t2 - t1, 1),
                    "statistics": round(t3 - t2, 1), "models": round(time.perf_counter() - t3, 1)},
        "statistics": stats,
        "models": models,
    }
    name = result_name(synth_info["world_version"], synth_info["world"])
    write_text(opts.out / f"world_gap.{name}.json", json.dumps(results, indent=2) + "\n")
    write_text(opts.out / f"table.{name}.md", table(results))
    return results


def main(argv: list[str] | None = None) -> dict[str, Any]:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--av2-root", type=Path, default=DEFAULT_AV2, help="Argoverse 2 scenarios (default: the shared sample)")
    p.add_argument("--av2-stride", type=int, default=1, help="every n-th eligible step per actor (data av2's default 1)")
    p.add_argument("--synth-scenes", type=int, default=48)
    p.add_argument("--synth-seed", type=int, default=0)
    p.add_argument("--synth-stride", type=int, default=10)
    p.add_argument("--world", default="{}", help="SyntheticWorldConfig overrides as JSON (default: the world's defaults)")
    p.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "world_gap")
    p.add_argument("--models", nargs="*", default=list(MODELS),
                   help="zoo checkpoints to run on both sides (none: skip); default: the synthetic vehicle checkpoints")
    p.add_argument("--threads", type=int, default=1)
    results = run(p.parse_args(argv))
    print(table(results), end="")
    return results


if __name__ == "__main__":
    main()
