"""`TrajectoryDataModule`: a dataset folder (or shard URLs) as Lightning's train/val/test/predict loaders.

It reads the manifest (`scgan_zoo.data.manifest`), writes the built-in synthetic dataset first when asked
(``synthetic``), picks the keys each loader decodes (the metric keys only where they are read) and makes
one `scgan_zoo.data.stream.ShardStream` + `ResumableLoader` per split, on this process's DDP rank (the
stream's docstring has the splitting, shuffling, resumption and bad-data rules).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import braceexpand
import lightning as L
import torch
from torch.utils.data import DataLoader

from scgan_zoo.batch import Batch
from scgan_zoo.data.filters import SampleFilter
from scgan_zoo.data.manifest import read_manifest, split_eligibility, split_future_observed
from scgan_zoo.data.stream import ResumableLoader, ShardStream, count_windows
from scgan_zoo.geometry import RasterGeometry
from scgan_zoo.schema import (
    KEYS,
    PAPER_LAYOUT,
    SCHEMA_CHANGES,
    SCHEMA_VERSION,
    TRAINING_KEYS,
    SampleShapes,
    TimeLayout,
)


def dataset_sample_properties(
    root: str | Path | None, synthetic: Mapping[str, Any] | None = None
) -> tuple[RasterGeometry | None, TimeLayout | None]:
    """The raster geometry and time layout of the samples a `TrajectoryDataModule` with this ``root`` /
    ``synthetic`` reads: those its manifest records (also of a dataset whose writing did not finish; a
    manifest without a layout is of the paper's), else (or where that is a synthetic dataset of another world,
    which `TrajectoryDataModule.prepare_data` regenerates) those the ``synthetic`` config would write;
    ``(None, None)`` when neither says (e.g. explicit shard URLs)."""
    path = Path(root) / "manifest.json" if root is not None else None
    if path is not None and path.is_file():
        try:
            manifest = json.loads(path.read_text())
        except json.JSONDecodeError as e:
            raise ValueError(f"{path}: corrupt manifest: {e}") from e
        if not isinstance(manifest, dict):
            raise ValueError(f"{path}: not a scgan_zoo dataset manifest (not a JSON object)")
        source = manifest.get("source")
        stale = False
        if synthetic is not None and isinstance(source, dict) and source.get("kind") == "synthetic":
            from scgan_zoo.data.build import SynthDatasetConfig
            from scgan_zoo.data.prepare import world_difference

            stale = world_difference(source, SynthDatasetConfig(**synthetic)) is not None
        if not stale:  # (a stale one is replaced by `prepare_data` with the one ``synthetic`` writes)
            sample = (manifest.get("write_config") or {}).get("sample") or {}
            raster = RasterGeometry.from_dict(sample["raster"]) if sample.get("raster") else None
            layout = TimeLayout.from_dict(sample["time_layout"]) if sample.get("time_layout") else PAPER_LAYOUT
            return raster, layout
    if synthetic is not None:
        from scgan_zoo.data.build import SynthDatasetConfig

        cfg = SynthDatasetConfig(**synthetic).sample_config()
        return cfg.raster, cfg.time_layout
    return None, None


class TrajectoryDataModule(L.LightningDataModule):
    """Shard folders (with a manifest) or explicit URLs -> train/val/test/predict loaders.

    Args:
        root: dataset folder written by ``python -m scgan_zoo data ...`` (``root/manifest.json``,
            ``root/{train,val,test}/shard-*.tar``).
        train_urls, val_urls, test_urls: explicit shard URLs instead of ``root`` (a list, or one string
            with webdataset brace notation such as ``pipe:cat /d/shard-{000000..000009}.tar``); training
            from URLs without a manifest needs ``epoch_batches``.
        batch_size: training batch size; eval_batch_size: for val/test/predict (default: batch_size).
        num_workers: dataloader worker processes per rank.
        shuffle_buffer: samples held for shuffling (training).
        epoch_batches: batches per rank per training epoch (default: one pass over the train split).
        seed: base seed of all data randomness. strict: raise on corrupt samples instead of skipping.
        predict_split: which split ``predict`` reads.
        synthetic: if ``root`` has no manifest, first write the built-in synthetic dataset there with
            these `scgan_zoo.data.build.SynthDatasetConfig` fields (``{"scenes": 40, "seed": 0}``); a synthetic
            dataset there of another world version or world config is regenerated (`prepare_data`).
        train_metric_data: also decode the keys only the metrics read (`schema.METRIC_KEYS`: drivable
            region, distance field, kink data) in training batches; off by default, since training never
            reads them and decoding them is most of the reading time.
        in_memory: keep the training split in memory after its first pass (read and decoded once, in the
            main process: the training loader then uses no worker processes). For small datasets, where
            a CPU run would otherwise re-read and re-decode every sample every epoch.
        train_require_future: train only on samples whose whole future is observed (`scgan_zoo.data.filters`):
            a dataset in the Argoverse 2 challenge's layout (``--targets focal|scored``) also holds targets
            without one. A no-op where the manifest says every training sample has its future.
        train_object_types: train only on targets of these ``meta.object_type`` values (e.g. ``[vehicle, bus]``
            for a vehicle-raster model on the challenge's focal tracks, which can be pedestrians or cyclists);
            None: every type. Validation, test and predict always read every sample.
        batch_by: ``"sample"`` (default: a training batch is ``batch_size`` samples) or ``"window"`` (a training
            batch is ``batch_size`` whole windows of ``meta["window"]``, as sgan batches sequences: every
            pedestrian of a window is in the batch with its future; the epoch is the windows // batch_size, counted
            by reading the training shards once). Evaluation batches are per sample either way.

    ``validate``/``test`` (and validation during ``fit``) refuse a split holding samples without an observed
    future (the challenge's test split): there is nothing to score them against; ``predict`` reads it.
    """

    def __init__(
        self,
        root: str | None = "data/synth",
        train_urls: str | list[str] | None = None,
        val_urls: str | list[str] | None = None,
        test_urls: str | list[str] | None = None,
        batch_size: int = 64,
        eval_batch_size: int | None = None,
        num_workers: int = 2,
        shuffle_buffer: int = 1000,
        epoch_batches: int | None = None,
        seed: int = 0,
        strict: bool = False,
        predict_split: str = "test",
        synthetic: dict[str, Any] | None = None,
        train_metric_data: bool = False,
        in_memory: bool = False,
        train_require_future: bool = True,
        train_object_types: list[str] | None = None,
        batch_by: str = "sample",
    ) -> None:
        super().__init__()
        if batch_by not in ("sample", "window"):
            raise ValueError(f"TrajectoryDataModule: batch_by must be 'sample' or 'window', got {batch_by!r}")
        for name, value, low in (("batch_size", batch_size, 1), ("eval_batch_size", eval_batch_size, 1),
                                 ("num_workers", num_workers, 0), ("shuffle_buffer", shuffle_buffer, 0),
                                 ("epoch_batches", epoch_batches, 1)):
            if value is not None and (not isinstance(value, int) or isinstance(value, bool) or value < low):
                raise ValueError(f"TrajectoryDataModule: {name} must be an integer >= {low}, got {value!r}")
        self.save_hyperparameters()
        self.root = Path(root) if root is not None else None
        self.explicit = {"train": train_urls, "val": val_urls, "test": test_urls}
        self.batch_size, self.eval_batch_size = batch_size, eval_batch_size or batch_size
        self.num_workers, self.shuffle_buffer = num_workers, shuffle_buffer
        self.epoch_batches, self.seed, self.strict = epoch_batches, seed, strict
        self.predict_split, self.synthetic = predict_split, synthetic
        self.train_metric_data, self.in_memory = train_metric_data, in_memory
        self.batch_by = batch_by
        self.train_filter = SampleFilter(train_require_future,
                                         None if train_object_types is None else tuple(train_object_types))
        self.manifest: dict[str, Any] | None = None
        self._loaders: dict[str, ResumableLoader] = {}

    # ------------------------------------------------------------------ data preparation
    def prepare_data(self) -> None:
        """Write (or finish writing) the synthetic dataset at ``root`` if ``synthetic`` is configured and
        ``root`` holds no complete dataset, or regenerate it there if it is a synthetic dataset of another
        world version or world config (rank 0 only; `scgan_zoo.data.prepare.ensure_synthetic_dataset` has the
        rules: an interrupted generation resumes, a regeneration is swapped in atomically, nothing but a
        dataset's own files is ever removed)."""
        if self.root is None or self.synthetic is None:
            return
        from scgan_zoo.data.build import SynthDatasetConfig
        from scgan_zoo.data.prepare import ensure_synthetic_dataset

        # Printed, not logged: a first run spends this time before any progress bar appears.
        ensure_synthetic_dataset(self.root, SynthDatasetConfig(**self.synthetic), say=lambda m: print(m, flush=True))
        manifest = read_manifest(self.root)
        version = manifest["schema_version"]
        if version != SCHEMA_VERSION:
            print(f"{self.root} holds a dataset of schema version {version} (this version writes "
                  f"{SCHEMA_VERSION}: {SCHEMA_CHANGES[SCHEMA_VERSION]}); it is used as it is, delete it to "
                  "write the current one", flush=True)

    def _split_urls(self, split: str) -> tuple[list[str], list[int] | None]:
        urls = self.explicit.get(split)
        if urls is not None:
            if isinstance(urls, str):
                urls = list(braceexpand.braceexpand(urls))
            return list(urls), None
        if self.root is None:
            raise ValueError(f"TrajectoryDataModule: no root and no {split}_urls given")
        if self.manifest is None:
            self.manifest = read_manifest(self.root)
        info = self.manifest["splits"].get(split)
        if info is None or not info["shards"]:
            have = {k: v.get("samples", 0) for k, v in self.manifest["splits"].items() if v.get("shards")}
            hint = ""
            if self.manifest.get("source", {}).get("kind") == "av2":
                hint = ("; an Argoverse 2 folder without train/val/test subfolders goes into one split: convert it "
                        "with `data av2 --split hash` (split by scenario id) or name the splits with --split-map")
            raise ValueError(f"{self.root / 'manifest.json'}: split {split!r} has no shards (samples per split: {have}){hint}")
        shards = [s for s in info["shards"] if s["samples"] > 0] or info["shards"]
        return [str(self.root / split / s["name"]) for s in shards], [s["samples"] for s in shards]

    def _rank_world(self) -> tuple[int, int]:
        if self.trainer is not None:
            return self.trainer.global_rank, self.trainer.world_size
        return 0, 1

    def split_has_metric_data(self, split: str) -> bool:
        """Whether ``split``'s shards carry `schema.METRIC_KEYS` (datasets written before lean training shards,
        and explicit URLs, are assumed to)."""
        if self.root is None or self.explicit.get(split) is not None:
            return True
        if self.manifest is None:
            self.manifest = read_manifest(self.root)
        return bool(self.manifest["splits"].get(split, {}).get("metric_data", True))

    def _keys(self, split: str, train: bool, metrics: bool) -> tuple[str, ...]:
        """The keys a loader decodes; a clear error when the metrics need keys the split was written without."""
        want = self.train_metric_data if train else metrics
        if not want:
            return TRAINING_KEYS if train or not self.split_has_metric_data(split) else KEYS
        if self.split_has_metric_data(split):
            return KEYS
        why = "train_metric_data=True asks for them" if train else "the off-road metrics of validate/test read them"
        raise ValueError(
            f"TrajectoryDataModule: split {split!r} of {self.root} was written without the drivable regions and "
            f"distance fields ({why}); rewrite the dataset with --train_metric_data true, or evaluate on val/test"
        )

    def make_stream(self, split: str, train: bool, rank: int | None = None, world_size: int | None = None,
                    metrics: bool = True) -> ShardStream:
        """The `ShardStream` of a split (``rank``/``world_size`` default to the trainer's); ``metrics``: an
        evaluation stream that needs the metric keys (prediction does not)."""
        r, w = self._rank_world()
        urls, counts = self._split_urls(split)
        by_window = train and self.batch_by == "window"
        window_counts = [count_windows(u) for u in urls] if by_window and self.epoch_batches is None else None
        return ShardStream(
            urls,
            batch_size=self.batch_size if train else self.eval_batch_size,
            train=train,
            counts=counts,
            rank=r if rank is None else rank,
            world_size=w if world_size is None else world_size,
            epoch_batches=self.epoch_batches if train else None,
            shuffle_buffer=self.shuffle_buffer,
            seed=self.seed,
            strict=self.strict,
            num_workers=0 if (train and self.in_memory) else self.num_workers,
            keys=self._keys(split, train, metrics),
            in_memory=train and self.in_memory,
            layout=SampleShapes.from_manifest(self.manifest) if self.manifest is not None else None,
            name=split,
            batch_by=self.batch_by if train else "sample",
            window_counts=window_counts,
            sample_filter=self._train_filter(split) if train else None,
        )

    def _train_filter(self, split: str) -> SampleFilter | None:
        """The training filter where it can drop something (the manifest knows when every future is observed)."""
        f = self.train_filter
        if f.require_future and f.object_types is None and self.manifest is not None \
                and self.explicit.get(split) is None:
            futures = split_future_observed(self.manifest, split)
            if futures.get("some", 0) == 0 and futures.get("none", 0) == 0:
                return None
        return f if f.active else None

    def require_observed_futures(self, split: str) -> None:
        """Raise a clear error when ``split`` holds samples without an observed future (validate/test need one)."""
        if self.root is None or self.explicit.get(split) is not None:
            return
        if self.manifest is None:
            self.manifest = read_manifest(self.root)
        none = split_future_observed(self.manifest, split).get("none", 0)
        if none:
            rule = split_eligibility(self.manifest, split)
            raise ValueError(
                f"TrajectoryDataModule: split {split!r} of {self.root} holds {none} samples without an observed future "
                f"(targets {rule.get('targets', rule['rule'])}; the Argoverse 2 test split has none): validate/test have "
                "nothing to score them against. Run `predict` on it (configs/av2_benchmark.yaml writes the challenge's "
                "submission), or validate/test on a split with futures (val)")

    def _loader(self, split: str, train: bool, metrics: bool = True) -> ResumableLoader:
        # One loader object per split, so its position survives across epochs and checkpoints.
        key = f"{split}-{train}-{metrics}"
        if key not in self._loaders:
            stream = self.make_stream(split, train, metrics=metrics)
            self._loaders[key] = ResumableLoader(
                stream, num_workers=stream.num_workers, pin_memory=torch.cuda.is_available()
            )
        return self._loaders[key]

    def train_dataloader(self) -> ResumableLoader:
        return self._loader("train", train=True)

    def val_dataloader(self) -> DataLoader:
        self.require_observed_futures("val")
        return self._loader("val", train=False)

    def test_dataloader(self) -> DataLoader:
        self.require_observed_futures("test")
        return self._loader("test", train=False)

    def predict_dataloader(self) -> DataLoader:
        loader = self._loader(self.predict_split, train=False, metrics=False)
        info = (self.manifest or {}).get("splits", {}).get(self.predict_split, {})
        if self.explicit.get(self.predict_split) is None and info.get("samples", 1) == 0:
            # Lightning would skip the predict loop, and its writers, without a word
            rule = split_eligibility(self.manifest, self.predict_split)
            hint = ""
            if self.manifest.get("source", {}).get("kind") == "av2" and rule["rule"] == "moving":
                hint = ("; the challenge's test scenarios have no future, so only `data av2 --targets focal` (or scored) "
                        "gives them samples")
            raise ValueError(f"TrajectoryDataModule: split {self.predict_split!r} of {self.root} has no samples "
                             f"({info.get('scenes', '?')} scenes, target rule {rule['rule']!r}): nothing to predict{hint}")
        return loader

    def on_after_batch_transfer(self, batch: Batch, dataloader_idx: int) -> Batch:
        return batch.to_float()
