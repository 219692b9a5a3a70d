"""Multi-node training for real: `fit` as two nodes of one process each (torchrun, a static rendezvous on
127.0.0.1, gloo), a checkpoint, a resume; the ranks read disjoint training samples and end with the same
weights."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest
import torch
import yaml

from scgan_zoo.data.build import SynthDatasetConfig, write_synthetic_dataset
from tests.test_training_e2e import tiny_config

REPO = Path(__file__).resolve().parents[1]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def four_shard_dataset(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("synth_nodes")
    write_synthetic_dataset(root, SynthDatasetConfig(
        scenes=6, seed=3, time_stride=20, scenes_per_shard=1, val_fraction=0.2, test_fraction=0.0,
        raster_height=32, raster_width=32, raster_resolution=2.0, raster_origin=(6, 16), field_height=30,
        field_width=20, field_resolution=5.0, field_origin=(10, 10), max_neighbors=4))
    return root


def _two_nodes(cfg: Path, reports: Path, *args: str) -> None:
    """Run ``fit`` as node 0 and node 1 of a 2-node torchrun job (one process each), concurrently."""
    port = _free_port()
    env = {k: v for k, v in os.environ.items()
           if k not in ("MASTER_ADDR", "MASTER_PORT", "WORLD_SIZE", "RANK", "LOCAL_RANK", "NODE_RANK")}
    env.update(PYTHONPATH=str(REPO), OMP_NUM_THREADS="1")
    procs = []
    for node in (0, 1):
        cmd = [sys.executable, "-m", "torch.distributed.run", "--nnodes", "2", "--nproc_per_node", "1",
               "--node_rank", str(node), "--master_addr", "127.0.0.1", "--master_port", str(port),
               "-m", "scgan_zoo", "fit", "--config", str(cfg), "--trainer.num_nodes", "2", "--trainer.devices", "1",
               "--trainer.accelerator", "cpu", "--trainer.callbacks+=tests.tasks._data.RankReport",
               f"--trainer.callbacks.out_dir={reports}", *args]
        procs.append(subprocess.Popen(cmd, cwd=cfg.parent, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                      text=True))
    logs = [p.communicate(timeout=600)[0] for p in procs]
    assert all(p.returncode == 0 for p in procs), "\n----\n".join(log[-3000:] for log in logs)


@pytest.mark.slow
def test_two_nodes_fit_resume_disjoint_shards_identical_weights(tmp_path, four_shard_dataset):
    cfg = tiny_config(tmp_path, four_shard_dataset)
    data = yaml.safe_load(cfg.read_text())
    data["data"]["epoch_batches"] = 6
    cfg.write_text(yaml.safe_dump(data))
    first, second = tmp_path / "first", tmp_path / "second"
    first.mkdir(), second.mkdir()
    _two_nodes(cfg, first, "--trainer.max_steps", "2")
    ranks = [torch.load(first / f"rank{r}.pt", weights_only=False) for r in (0, 1)]
    assert [(r["world_size"], r["num_nodes"], r["generator_steps"]) for r in ranks] == [(2, 2, 2)] * 2
    seen = [set(r["seen"]) for r in ranks]
    assert seen[0] and seen[1] and not seen[0] & seen[1]  # each rank reads its own shards
    for k, v in ranks[0]["state_dict"].items():
        assert torch.equal(v, ranks[1]["state_dict"][k]), k
    ckpt = tmp_path / "ckpt" / "last.ckpt"
    assert torch.load(ckpt, weights_only=False)["global_step"] == 2
    _two_nodes(cfg, second, "--trainer.max_steps", "4", "--ckpt_path", str(ckpt))
    resumed = [torch.load(second / f"rank{r}.pt", weights_only=False) for r in (0, 1)]
    assert [r["generator_steps"] for r in resumed] == [4, 4]
    for k, v in resumed[0]["state_dict"].items():
        assert torch.equal(v, resumed[1]["state_dict"][k]), k
    assert any(not torch.equal(v, ranks[0]["state_dict"][k]) for k, v in resumed[0]["state_dict"].items())
