"""`benchmarks.world_gap`: its per-group statistics against the zoo's metric functions and naive counts."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from benchmarks import world_gap
from scgan_zoo.data.build import SynthDatasetConfig, SyntheticSceneLoader
from scgan_zoo.metrics.functional import offroad_false_positive_rate
from scgan_zoo.models.constant_velocity import extrapolate, future_times

WORLD = {"num_vehicles": [6, 8], "num_pedestrians": [0, 1], "num_cyclists": [0, 0], "num_steps": 70}
GEOMETRY = dict(raster_height=32, raster_width=32, raster_resolution=2.0, raster_origin=(6, 16),
                field_height=40, field_width=30, field_resolution=2.0, field_origin=(10, 15))


@pytest.fixture(scope="module")
def group():
    cfg = SynthDatasetConfig(seed=1, world=WORLD, oracle_futures=0, **GEOMETRY)
    sc, load = cfg.sample_config(), SyntheticSceneLoader(1, WORLD)
    records = [world_gap.scene_record(load(i), sc, time_stride=5) for i in range(2)]
    return world_gap.merge(records), sc, records


def test_merge_concatenates_the_scenes(group):
    rec, _, records = group
    assert rec["samples"] == sum(r["samples"] for r in records) > 10 and rec["scenes"] == 2
    assert rec["history"].shape[0] == len(rec["region"]) == len(rec["decoded"]) == rec["samples"]


def test_group_statistics_agree_with_the_metric_functions(group):
    rec, sc, _ = group
    stats = world_gap.group_statistics(rec, sc)
    speed = rec["history"][:, -1, 2]
    assert stats["stationary_share"] == pytest.approx(np.mean(speed < 0.5))
    assert stats["speed"]["p50"] == pytest.approx(np.median(speed))
    assert sum(stats["manoeuvres"].values()) == pytest.approx(1.0)
    # constant velocity's ORFP by the functional metric (exact path), computed independently
    layout = sc.time_layout
    h = torch.from_numpy(rec["history"]).double()
    cv = extrapolate(h, torch.from_numpy(rec["history_valid"]), future_times(layout.future_steps, layout.future_dt).double(),
                     layout.history_dt)
    want = offroad_false_positive_rate(cv[:, None], torch.from_numpy(rec["future"]).double(), rec["region"],
                                       torch.from_numpy(rec["future_valid"]), path="exact")
    assert stats["constant_velocity"]["orfp_avg"] == pytest.approx(float(want))
    fde = torch.linalg.vector_norm(cv[:, -1] - torch.from_numpy(rec["future"][:, -1]).double(), dim=-1)
    assert stats["constant_velocity"]["fde"]["mean"] == pytest.approx(float(fde.mean()))
    assert stats["ground_truth_offroad_share"] == 0.0  # the synthetic world's vehicles keep to their lanes
    results = {"statistics": {"synthetic": stats}}
    text = world_gap.table(results)
    assert text.count("\n") == len(world_gap.ROWS) + 2 and "| stationary (< 0.5 m/s) % |" in text
