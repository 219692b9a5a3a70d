"""benchmarks/common.py: the resumable fit, atomic text, the environment record, the CLI object."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from benchmarks import common


class _FakeTrainer:
    """Records `fit` calls and writes a checkpoint file where `save_checkpoint` is asked to."""

    def __init__(self) -> None:
        self.resumed_from: list[str | None] = []

    def fit(self, model, datamodule=None, ckpt_path=None) -> None:
        self.resumed_from.append(ckpt_path)

    def save_checkpoint(self, path) -> None:
        Path(path).write_bytes(b"weights")


def test_fit_resumable_resumes_only_its_own_checkpoints(tmp_path: Path) -> None:
    cli = argparse.Namespace(trainer=_FakeTrainer(), model=None, datamodule=None)
    args, work = ["--seed_everything", "0"], tmp_path / "run"
    work.mkdir()
    common.fit_resumable(cli, args, work, "run")  # fresh: stamped, fitted from scratch, final written
    assert json.loads((work / "args.json").read_text()) == args
    assert common.final_checkpoint(work, args).read_bytes() == b"weights"
    assert not list(work.glob("*.tmp"))
    (work / "last.ckpt").write_bytes(b"mid-run")
    common.fit_resumable(cli, args, work, "run")  # same arguments: resumed
    assert cli.trainer.resumed_from == [None, str(work / "last.ckpt")]
    assert common.final_checkpoint(work, ["--seed_everything", "1"]) != common.final_checkpoint(work, args)
    with pytest.raises(SystemExit, match="other arguments"):
        common.fit_resumable(cli, ["--seed_everything", "1"], work, "run")
    (work / "args.json").unlink()
    with pytest.raises(SystemExit, match="no args.json"):  # cannot be checked: refused, not resumed
        common.fit_resumable(cli, args, work, "run")
    assert len(cli.trainer.resumed_from) == 2


def test_write_text_is_atomic_utf8_and_leaves_no_temporary_file(tmp_path: Path) -> None:
    path = tmp_path / "sub" / "table.md"
    common.write_text(path, "2.333 ± 1.528\n")
    assert path.read_bytes() == "2.333 ± 1.528\n".encode()
    assert [p.name for p in path.parent.iterdir()] == ["table.md"]


def test_yaml_value_is_one_line() -> None:
    assert common.yaml_value([{"a": 1, "b": [2, 3]}]) == "[{a: 1, b: [2, 3]}]"
    assert common.yaml_value(None) == "null" and common.yaml_value("x") == "x"


def test_environment_records_the_machine_and_the_extras() -> None:
    import os
    import platform

    import torch

    env = common.environment(accelerator="cpu")
    assert env["torch"] == torch.__version__ and env["python"] == platform.python_version()
    assert env["cpus"] == os.cpu_count() and env["torch_threads"] == torch.get_num_threads()
    assert env["accelerator"] == "cpu" and isinstance(env["load_average_1min"], float)
    json.dumps(env)  # a record field: plain JSON


def test_make_cli_parses_its_arguments_not_the_process_ones(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    import sys

    monkeypatch.setattr(sys, "argv", ["benchmark", "--steps", "3"])  # the benchmark's own arguments
    cli = common.make_cli(["--config", str(common.REPO / "configs/models/constant_velocity.yaml"), "--data.root",
                           str(tmp_path), "--data.synthetic", "null", "--trainer.logger", "false"])
    assert type(cli.model).__name__ == "ForecastEvaluation" and sys.argv == ["benchmark", "--steps", "3"]


def test_evaluate_gives_the_logged_metrics_and_the_added_results() -> None:
    import torch
    from lightning.pytorch import LightningDataModule
    from torch.utils.data import DataLoader
    from torchmetrics import MeanMetric

    from scgan_zoo.metrics import BatchMetric, DisplacementError
    from scgan_zoo.tasks import ForecastEvaluation
    from tests.conftest import random_batch

    class MeanFinalX(MeanMetric):  # an added metric fed (preds, batch): the mean final x of sample 0
        def update(self, preds, batch):
            super().update(preds[:, 0, -1, 0])

    batches = [random_batch(3, seed=s) for s in range(2)]

    class Data(LightningDataModule):  # the same batches for both splits, moved as TrajectoryDataModule does
        def val_dataloader(self):
            return DataLoader(batches, batch_size=None)

        test_dataloader = val_dataloader

        def transfer_batch_to_device(self, batch, device, dataloader_idx):
            return batch.to(device)

    dm = Data()
    task = ForecastEvaluation("constant_velocity")
    task.add_evaluation_metrics({"final_x": MeanFinalX(), "ade": BatchMetric(DisplacementError("avg", "min"), 20)})
    expected = torch.cat([task.sample(b, 1)[:, 0, -1, 0] for b in batches]).double().mean()  # no randomness
    for split in ("val", "test"):
        out = common.evaluate(task, dm, split)
        assert not any("/" in k for k in out)
        assert out["final_x"] == pytest.approx(float(expected), rel=1e-6)
        assert out["ade"] == pytest.approx(out["l2_min20_avg"], rel=1e-6)  # the same metric, logged by the task


def test_evaluate_per_scene_pools_back_to_the_logged_metrics() -> None:
    import dataclasses

    from lightning.pytorch import LightningDataModule
    from torch.utils.data import DataLoader

    from scgan_zoo.metrics import pooled_value
    from scgan_zoo.tasks import ForecastEvaluation
    from tests.conftest import random_batch

    scenes = (["a", "b", "a"], ["b", "c"])
    batches = [random_batch(len(ids), seed=s) for s, ids in enumerate(scenes)]
    batches = [dataclasses.replace(b, meta=[{**m, "scene_id": i} for m, i in zip(b.meta, ids, strict=True)])
               for b, ids in zip(batches, scenes, strict=True)]

    class Data(LightningDataModule):
        def val_dataloader(self):
            return DataLoader(batches, batch_size=None)

        test_dataloader = val_dataloader

        def transfer_batch_to_device(self, batch, device, dataloader_idx):
            return batch.to(device)

    task = ForecastEvaluation("constant_velocity")
    out = common.evaluate(task, Data(), "test", per_scene=True)
    per_scene = out["per_scene"]
    assert sorted(per_scene) == ["a", "b", "c"] and [per_scene[s]["actors"] for s in "abc"] == [2, 2, 1]
    for column in ("l2_mean3_avg", "l2_min20_avg", "l2_mean3_final", "spread20_final"):
        assert pooled_value(per_scene, column) == pytest.approx(out[column], rel=1e-9, abs=1e-12)
    assert not any(k in out for k in common.SCENE_METRICS)  # merged into per_scene (no oracle here: none of its columns)
    assert "oracle_coverage20" not in per_scene["a"]["sums"]
    val = common.evaluate(task, Data(), "val")  # the scene metrics stay added, but their results are not returned
    assert "per_scene" not in val and not any(k in val for k in common.SCENE_METRICS)
