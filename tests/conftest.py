"""Shared fixtures: tiny geometries, random schema-conformant batches, the Argoverse 2 sample path."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import pytest
import torch

# One intra-op thread for the whole suite (and, through the environment, for the commands it starts): its models
# and batches are tiny, and on a 2-core machine a second thread only adds synchronisation; with the cores busy it
# makes a tiny fit 10-40x slower (timm's small MobileNet forward + backward at batch 4: 0.025 s on one thread
# against 0.41 s on two, measured with other work on the machine). Tests that time or compare threads set them.
os.environ.setdefault("OMP_NUM_THREADS", "1")
torch.set_num_threads(1)

from scgan_zoo.batch import Batch
from scgan_zoo.geometry import RasterGeometry
from scgan_zoo.render.distance_field import KINK_CORNERS
from scgan_zoo.schema import FUTURE_STEPS, HISTORY_STEPS, SEGMENT_COLUMNS, STATE_DIM, TimeLayout

TINY_RASTER = RasterGeometry(height=32, width=32, resolution=2.0, origin=(6, 16))
TINY_FIELD = RasterGeometry(height=30, width=20, resolution=5.0, origin=(10, 10))

AV2_SAMPLE = Path(
    os.environ.get("SCGAN_ZOO_AV2_SAMPLE", Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "argoverse2" / "sample")
).resolve()


@pytest.fixture(scope="session")
def av2_sample() -> Path:
    """The shared Argoverse 2 sample folder; skips only when it is absent."""
    if not AV2_SAMPLE.is_dir():
        pytest.skip(f"Argoverse 2 sample not found at {AV2_SAMPLE} (set SCGAN_ZOO_AV2_SAMPLE)")
    return AV2_SAMPLE


ETH_UCY = Path(
    os.environ.get("SCGAN_ZOO_ETH_UCY", Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "eth_ucy")
).resolve()


@pytest.fixture
def eth_ucy() -> Path:
    """The shared ETH/UCY leave-one-out folders; skips only when they are absent."""
    if not ETH_UCY.is_dir():
        pytest.skip(f"ETH/UCY data not found at {ETH_UCY} (set SCGAN_ZOO_ETH_UCY)")
    return ETH_UCY


def random_batch(*args: Any, **kwargs: Any) -> Batch:
    """`random_batch_dict` as a `Batch`."""
    return Batch.from_dict(random_batch_dict(*args, **kwargs))


def random_batch_dict(
    batch_size: int = 4,
    raster: RasterGeometry = TINY_RASTER,
    field: RasterGeometry = TINY_FIELD,
    max_neighbors: int = 3,
    seed: int = 0,
    layout: TimeLayout | None = None,
) -> dict[str, Any]:
    """The collated schema's keys, shapes and dtypes (random content, for model tests), as a dict; ``layout``
    (default the paper's) sets the history rows and future points (and is then named in ``meta``)."""
    g = torch.Generator().manual_seed(seed)
    B = batch_size
    S, T = (layout.history_steps, layout.future_steps) if layout else (HISTORY_STEPS, FUTURE_STEPS)
    if layout:
        hist_t, fut_t = torch.tensor(layout.history_times()), torch.tensor(layout.future_times())
    else:
        hist_t, fut_t = torch.linspace(-0.4, 4.0, S + T)[:S], torch.arange(1, T + 1) * 0.5
    speed = 2.0 + 8.0 * torch.rand(B, 1, generator=g)
    x = speed * hist_t
    history = torch.zeros(B, S, STATE_DIM)
    history[..., 0] = x - x[:, -1:]
    history[..., 2] = speed
    future = torch.stack([speed * fut_t, torch.zeros(B, T)], -1)
    future = future + 0.3 * torch.randn(B, T, 2, generator=g)
    neighbors = torch.randn(B, max_neighbors, S, STATE_DIM, generator=g) * 5
    neighbors_valid = torch.rand(B, max_neighbors, 1, generator=g).expand(-1, -1, S) > 0.3
    return {
        "raster": torch.rand(B, 3, raster.height, raster.width, generator=g),
        "history": history,
        "history_valid": torch.ones(B, S, dtype=torch.bool),
        "future": future,
        "future_valid": torch.ones(B, T, dtype=torch.bool),
        "neighbors": neighbors * neighbors_valid[..., None],
        "neighbors_valid": neighbors_valid.clone(),
        "drivable_dist": torch.rand(B, field.height, field.width, generator=g) * 4 - 1,
        # no kink cells (the datamodule's layout: see scgan_zoo.schema)
        "drivable_kink_index": torch.zeros(B, field.height, field.width, dtype=torch.int16),
        "drivable_kink_segments": torch.zeros(B, 2, KINK_CORNERS, dtype=torch.int32),
        "drivable_segments": torch.zeros(B, 1, len(SEGMENT_COLUMNS)),
        "drivable": [b""] * B,
        "meta": [
            {"scene_id": f"s{i}", "actor_id": str(i), "raster_geometry": raster.to_dict(),
             "drivable_dist_geometry": field.to_dict(), **({"time_layout": layout.to_dict()} if layout else {})}
            for i in range(B)
        ],
    }


@pytest.fixture
def make_batch():
    return random_batch


@pytest.fixture(autouse=True)
def _no_leftover_process_group():
    """In-process fits with a DDP strategy (one device) leave a gloo group and MASTER_* variables behind;
    clear them so later tests that start their own DDP processes get free ports."""
    before = {k: os.environ.get(k) for k in ("MASTER_ADDR", "MASTER_PORT")}
    yield
    if torch.distributed.is_available() and torch.distributed.is_initialized():
        torch.distributed.destroy_process_group()
    for k, v in before.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v
