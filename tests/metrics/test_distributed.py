"""DDP: every metric synced over two CPU (gloo) processes equals the single-process value."""

from __future__ import annotations

import dataclasses
import socket

import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from scgan_zoo.batch import Batch
from scgan_zoo.metrics import (
    ByScene,
    DisplacementError,
    OffRoadDistance,
    OffRoadFalsePositive,
    oracle_metrics,
    paper_metrics,
    pooled_value,
)
from scgan_zoo.metrics.forecasting import leaderboard_metrics, leaderboard_names
from tests.metrics.helpers import with_oracle
from tests.metrics.test_collection import _batch

# Unequal shards (4 actors vs 1) so that averaging per-rank means would give a different value.
SPLITS = ((0, 4), (4, 5))


def _metrics() -> dict:
    return {
        "ade_mean": DisplacementError("avg", "mean"),
        "fde_min": DisplacementError("final", "min"),
        "ord_fast": OffRoadDistance("avg", "fast"),
        "ord_exact": OffRoadDistance("final", "exact"),
        "orfp_fast": OffRoadFalsePositive("avg", "fast"),
        "orfp_exact": OffRoadFalsePositive("final", "exact"),
    }


def _data() -> tuple[torch.Tensor, Batch]:
    preds, batch = _batch(B=5, seed=3)
    batch = dataclasses.replace(batch, meta=[{**m, "scene_id": s} for m, s in zip(batch.meta, "xyxyy", strict=True)])
    return preds, with_oracle(preds, batch)  # scene y spans both ranks' shards


def _evaluate(preds: torch.Tensor, batch: Batch) -> dict[str, float]:
    values = {}
    for name, m in _metrics().items():
        m.update_from_batch(preds, batch)
        values[name] = m.compute().item()
    collection = paper_metrics()
    collection.update(preds, batch)
    values.update({f"paper/{k}": v.item() for k, v in collection.compute().items()})
    oracle = oracle_metrics()
    oracle.update(preds, batch)
    values.update({f"oracle/{k}": v.item() for k, v in oracle.compute().items()})
    by_scene = ByScene(paper_metrics())
    by_scene.update(preds, batch)
    per_scene = by_scene.compute()
    values.update({f"scene/{s}/{k}": pooled_value(per_scene, k, [s]) for s in per_scene for k in paper_metrics()})
    # the samples as weighted modes (probabilities from the first coordinate, fixed per actor)
    probs = torch.softmax(preds[:, :, 0, 0].double(), dim=1).float()
    board = leaderboard_metrics()
    board.update(preds, probs, batch.future, batch.future_valid)
    values.update({f"leaderboard/{k}": v for k, v in leaderboard_names(board.compute()).items()})
    return values


def _worker(rank: int, port: int, out: str) -> None:
    dist.init_process_group("gloo", init_method=f"tcp://127.0.0.1:{port}", rank=rank, world_size=2)
    try:
        torch.set_num_threads(1)
        preds, batch = _data()
        lo, hi = SPLITS[rank]
        values = _evaluate(preds[lo:hi], batch[lo:hi])  # compute() syncs across ranks
        if rank == 0:
            torch.save(values, out)
    finally:
        dist.destroy_process_group()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
@pytest.mark.skipif(not dist.is_available() or not dist.is_gloo_available(), reason="needs torch.distributed gloo")
def test_synced_value_equals_single_process(tmp_path):
    out = str(tmp_path / "rank0.pt")
    mp.spawn(_worker, args=(_free_port(), out), nprocs=2, join=True)
    synced = torch.load(out)
    preds, batch = _data()
    single = _evaluate(preds, batch)
    assert sorted(synced) == sorted(single)
    for name in single:
        assert synced[name] == pytest.approx(single[name], rel=1e-6, nan_ok=True), name
    # the shards alone disagree with the whole, so the test would catch a missing sync
    lo, hi = SPLITS[0]
    alone = _evaluate(preds[lo:hi], batch[lo:hi])
    for name in ("ade_mean", "oracle/oracle_coverage20", "oracle/oracle_min20_avg", "scene/y/l2_mean3_avg"):
        assert alone[name] != pytest.approx(single[name]), name
