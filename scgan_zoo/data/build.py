"""Dataset builders: a source's scenes -> sharded samples (`write_dataset`), one function per source."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, Literal

from scgan_zoo.data.manifest import WriteConfig
from scgan_zoo.data.writer import SampleExtras, write_dataset
from scgan_zoo.geometry import RasterGeometry
from scgan_zoo.scene import Scene
from scgan_zoo.schema import (
    ETH_UCY_LAYOUT,
    INTERACTION_LAYOUT,
    PAPER_LAYOUT,
    SampleConfig,
    TimeLayout,
    default_drivable_field,
)

if TYPE_CHECKING:
    from scgan_zoo.sources.synthetic import SyntheticWorldConfig
    from scgan_zoo.sources.synthetic.oracle import OracleConfig


def split_counts(n: int, val_fraction: float, test_fraction: float, val_scenes: int | None = None,
                 test_scenes: int | None = None) -> tuple[int, int, int]:
    """(train, val, test) scene counts; val and test get at least one scene each when n >= 3. ``val_scenes`` /
    ``test_scenes``, where given, are that split's count instead of its fraction's (at least one train scene
    must remain)."""
    if not (0 <= val_fraction < 1 and 0 <= test_fraction < 1 and val_fraction + test_fraction < 1):
        raise ValueError(f"bad split fractions val={val_fraction} test={test_fraction}")
    for name, count in (("val_scenes", val_scenes), ("test_scenes", test_scenes)):
        if count is not None and (isinstance(count, bool) or not isinstance(count, int) or count < 0):
            raise ValueError(f"{name} must be a scene count >= 0 or None, got {count!r}")
    n_val = max(1 if n >= 3 and val_fraction > 0 else 0, round(n * val_fraction)) if val_scenes is None else val_scenes
    n_test = max(1 if n >= 3 and test_fraction > 0 else 0, round(n * test_fraction)) if test_scenes is None else test_scenes
    if n_val + n_test >= n:
        raise ValueError(f"{n} scenes leave no training scene with {n_val} val and {n_test} test scenes")
    return n - n_val - n_test, n_val, n_test


@dataclass
class SampleLayout:
    """Sample geometry shared by the dataset builders (`RasterGeometry` fields; see `scgan_zoo.geometry`).

    Args:
        raster_height: scene raster rows (pixels).
        raster_width: scene raster columns (pixels).
        raster_resolution: metres per raster pixel.
        raster_origin: (pixel rows behind, pixel columns left of) the actor; None: the paper's proportions for
            the raster's size (`RasterGeometry.default_origin`: (50, 150) on 300 x 300, (11, 32) on 64 x 64).
        field_height: drivable distance-field rows.
        field_width: drivable distance-field columns.
        field_resolution: metres per distance-field cell.
        field_origin: (cells behind, cells left of) the actor in the distance field.
        max_neighbors: nearest other actors kept per sample (zero-padded).
        history_steps, history_dt, future_steps, future_dt: the samples' `TimeLayout` (states / points and
            their spacing in seconds, whole multiples of the tracks' 0.1 s); the paper's by default.
        train_metric_data: also write the keys only the metrics read (drivable region, distance field,
            kink data) into the train split; val and test always have them.
    """

    raster_height: int = 300
    raster_width: int = 300
    raster_resolution: float = 0.2
    raster_origin: tuple[float, float] | None = None
    field_height: int = 300
    field_width: int = 200
    field_resolution: float = 0.5
    field_origin: tuple[float, float] = (100, 100)
    max_neighbors: int = 16
    history_steps: int = PAPER_LAYOUT.history_steps
    history_dt: float = PAPER_LAYOUT.history_dt
    future_steps: int = PAPER_LAYOUT.future_steps
    future_dt: float = PAPER_LAYOUT.future_dt
    train_metric_data: bool = False

    @property
    def time_layout(self) -> TimeLayout:
        return TimeLayout(self.history_steps, self.history_dt, self.future_steps, self.future_dt)

    def sample_config(self, min_track_category: int = 0) -> SampleConfig:
        origin = self.raster_origin
        if origin is None:
            origin = RasterGeometry.default_origin(self.raster_height, self.raster_width)
        return SampleConfig(
            raster=RasterGeometry(self.raster_height, self.raster_width, self.raster_resolution, tuple(origin)),
            drivable_field=RasterGeometry(self.field_height, self.field_width, self.field_resolution, tuple(self.field_origin)),
            max_neighbors=self.max_neighbors,
            min_track_category=min_track_category,
            time_layout=self.time_layout,
        )


@dataclass
class SynthDatasetConfig(SampleLayout):
    """What `write_synthetic_dataset` writes. Scene ``i`` uses world seed ``seed * 1_000_003 + i``.

    Raster and distance-field geometry default to the paper's (300 x 300 at 0.2 m) and
    `schema.default_drivable_field`; small values make CPU-sized datasets.

    Args:
        scenes: number of synthetic scenes (11 s each).
        seed: dataset seed (the same seed gives the same bytes).
        val_fraction: fraction of scenes in the val split (at least one scene when scenes >= 3).
        test_fraction: fraction of scenes in the test split (at least one scene when scenes >= 3).
        val_scenes: the val split's number of scenes, in place of ``val_fraction`` (None: the fraction).
        test_scenes: the test split's number of scenes, in place of ``test_fraction`` (None: the fraction).
            Splits are by scene index (train the first scenes, then val, then test), so a larger test split
            by fraction moves scenes out of train; with counts, ``scenes`` and ``test_scenes`` both raised by n
            keep the train and val scenes and add n test scenes after them.
        scenes_per_shard: scenes whose samples go into one shard (the unit of parallelism and resume).
        time_stride: keep every n-th eligible time step of each actor.
        workers: processes writing shards in parallel (0 or 1: in this process).
        world: `SyntheticWorldConfig` overrides, e.g. {num_vehicles: [10, 20]}.
        oracle_futures: K, the distribution oracle's draws per val/test sample
            (`scgan_zoo.sources.synthetic.oracle`: ``oracle_futures.npy`` / ``oracle_weights.npy``, J <= K
            distinct futures with weights count / K); 0: no oracle.
        oracle_candidates: the oracle's prior draws per actor, weighted by each sample's history before the
            K are resampled (more: closer to the exact posterior, slower).
    """

    scenes: int = 100
    seed: int = 0
    val_fraction: float = 0.1
    test_fraction: float = 0.1
    val_scenes: int | None = None
    test_scenes: int | None = None
    scenes_per_shard: int = 4
    time_stride: int = 5
    workers: int = 0
    world: dict[str, Any] = field(default_factory=dict)
    oracle_futures: int = 32
    oracle_candidates: int = 256

    def oracle(self) -> OracleConfig | None:
        """The oracle's config (None with ``oracle_futures = 0``)."""
        from scgan_zoo.sources.synthetic.oracle import OracleConfig

        if self.oracle_futures == 0:
            return None
        return OracleConfig(futures=self.oracle_futures, candidates=self.oracle_candidates)

    def world_config(self) -> SyntheticWorldConfig:
        """The `SyntheticWorldConfig` of ``world`` (the defaults where it says nothing); a ValueError names an
        unknown field."""
        from dataclasses import fields as dataclass_fields

        from scgan_zoo.sources.synthetic import SyntheticWorldConfig

        unknown = sorted(set(self.world) - {f.name for f in dataclass_fields(SyntheticWorldConfig)})
        if unknown:
            raise ValueError(f"SynthDatasetConfig.world: unknown SyntheticWorldConfig field(s) {unknown}")
        return SyntheticWorldConfig(**self.world)

    def source_info(self) -> dict[str, Any]:
        """What the manifest's ``source`` records of this dataset: the seeds, splits, world overrides
        (``world``), the whole resolved world config (``world_config``), the world version
        (``world_version``, `scgan_zoo.sources.synthetic.WORLD_VERSION`) and the oracle."""
        from scgan_zoo.sources.synthetic import WORLD_VERSION

        oracle = self.oracle()
        # the split counts only where set, so that the manifests of datasets split by fraction stay as they were
        counts = {k: v for k, v in (("val_scenes", self.val_scenes), ("test_scenes", self.test_scenes)) if v is not None}
        return {"kind": "synthetic", "scenes": self.scenes, "seed": self.seed, "world": dict(self.world),
                "world_config": self.world_config().to_dict(), "world_version": WORLD_VERSION,
                "val_fraction": self.val_fraction, "test_fraction": self.test_fraction, **counts,
                "oracle": None if oracle is None else {**asdict(oracle), "splits": list(ORACLE_SPLITS)}}


ORACLE_SPLITS = ("val", "test")
"""The splits whose synthetic samples carry the distribution oracle (training never reads it)."""


class SyntheticSceneLoader:
    """Picklable ``ref -> Scene`` for the process pool: ref is the scene index; with an ``oracle`` config its
    `sample_extras` adds the distribution oracle to the samples of `ORACLE_SPLITS`."""

    def __init__(self, seed: int, world: dict[str, Any], oracle: OracleConfig | None = None) -> None:
        self.seed, self.world, self.oracle = seed, world, oracle

    def world_seed(self, index: int) -> int:
        return self.seed * 1_000_003 + int(index)

    def __call__(self, index: int) -> Scene:
        from scgan_zoo.sources.synthetic import SyntheticWorldConfig, generate_scene

        return generate_scene(self.world_seed(index), SyntheticWorldConfig(**self.world))

    def sample_extras(self, index: int, scene: Scene, split: str) -> SampleExtras | None:
        """``(actor, t, sample) -> {"oracle_futures", "oracle_weights"}`` for the samples of scene ``index`` in
        ``split`` (`scgan_zoo.data.writer.sample_extras`), or None: no oracle, or not a split of `ORACLE_SPLITS`."""
        if self.oracle is None or split not in ORACLE_SPLITS:
            return None
        from scgan_zoo.sources.synthetic import SyntheticWorldConfig
        from scgan_zoo.sources.synthetic.oracle import SyntheticOracle

        return SyntheticOracle(self.world_seed(index), SyntheticWorldConfig(**self.world), self.oracle).sample_entries


def synthetic_splits(config: SynthDatasetConfig) -> dict[str, list[int]]:
    """The scene indices of each split of the synthetic dataset ``config`` describes."""
    n_train, n_val, _ = split_counts(config.scenes, config.val_fraction, config.test_fraction, config.val_scenes,
                                     config.test_scenes)
    idx = list(range(config.scenes))
    return {"train": idx[:n_train], "val": idx[n_train : n_train + n_val], "test": idx[n_train + n_val :]}


def synthetic_write_config(config: SynthDatasetConfig) -> WriteConfig:
    """How the synthetic dataset ``config`` describes is laid out into shards."""
    return WriteConfig(sample=config.sample_config(), scenes_per_shard=config.scenes_per_shard,
                       time_stride=config.time_stride, train_metric_data=config.train_metric_data)


def write_synthetic_dataset(out: Path, config: SynthDatasetConfig, progress=None,
                            partition: tuple[int, int] | None = None, executor: str = "processes") -> dict[str, Any]:
    """Write (or resume writing) the built-in synthetic dataset to ``out``; returns the manifest (with
    ``partition=(i, n)`` only that partition's shards and its record: `scgan_zoo.data.writer.write_dataset`)."""
    refs = synthetic_splits(config)
    return write_dataset(Path(out), refs, SyntheticSceneLoader(config.seed, dict(config.world), config.oracle()),
                         synthetic_write_config(config),
                         config.source_info(),
                         workers=config.workers, progress=progress, partition=partition, executor=executor)


@dataclass
class Av2DatasetConfig(SampleLayout):
    """What `write_av2_dataset` writes from an Argoverse 2 motion-forecasting folder.

    Splits: with ``split="by_folder"`` a scenario goes to the split named by the first folder of its
    path (the root itself included, so ``--root .../val`` works) that is a key of ``split_map`` (default: train/val/test map to themselves;
    others go to ``default_split``). With ``split="hash"`` scenarios are ordered by the SHA-1 of their
    id and cut into train/val/test by ``val_fraction``/``test_fraction`` (deterministic, by scene). With
    ``split="list"`` ``split_scenarios`` names each split's scenarios (ids or unique id prefixes, e.g. the
    first 8 characters), so scenarios can be rotated through the splits as folds; a scenario it does not
    name is not converted.
    Targets: ``targets="all"`` takes every moving vehicle/bus fully observed over its sample, at every step
    (the paper used every actor at every step); ``"focal"`` and ``"scored"`` follow the challenge: one sample
    per focal track (``"focal"``, the single-agent track) or per scored and focal track (category >= 2,
    ``"scored"``, the multi-agent track) at the benchmark's t_c ``current_step`` in every split, of any type
    and speed, its future written where the file has it (none in the test split's 50-step scenarios:
    ``future_valid`` all False). Training can filter those samples when it reads them
    (`scgan_zoo.data.filters`); the manifest records the rule of each split (``splits.<split>.eligibility``).

    Args:
        split: "by_folder" (train/val/test folders), "hash" (by scenario id) or "list" (``split_scenarios``).
        split_map: folder name -> output split, for split="by_folder".
        split_scenarios: output split (train/val/test) -> scenario ids or unique id prefixes, for split="list".
        default_split: output split of scenarios under no folder of split_map.
        val_fraction: fraction of scenarios in val, for split="hash".
        test_fraction: fraction of scenarios in test, for split="hash".
        targets: "all" moving vehicles/buses, or the challenge's "scored" (and focal) tracks, or its "focal" one.
        current_step: t_c of ``targets`` "focal"/"scored": the last observed step (49: 50 observed states).
        scenes_per_shard: scenarios whose samples go into one shard (the unit of parallelism and resume).
        time_stride: keep every n-th eligible time step of each actor (1 = every step, as the paper).
        workers: processes converting in parallel (0 or 1: in this process).
        skip_bad: log, count and skip unreadable scenarios and failing samples instead of stopping.
    """

    split: Literal["by_folder", "hash", "list"] = "by_folder"
    split_map: dict[str, str] = field(default_factory=lambda: {"train": "train", "val": "val", "test": "test"})
    default_split: str = "train"
    val_fraction: float = 0.1
    test_fraction: float = 0.1
    split_scenarios: dict[str, list[str]] | None = None
    targets: Literal["all", "scored", "focal"] = "all"
    current_step: int = 49
    scenes_per_shard: int = 16
    time_stride: int = 1
    workers: int = 0
    skip_bad: bool = False

    benchmark_targets: ClassVar[bool] = True  # "focal"/"scored" take the challenge's rule (not INTERACTION's)

    def sample_config(self, min_track_category: int | None = None) -> SampleConfig:
        categories = {"all": 0, "scored": 2, "focal": 3}
        if self.targets not in categories:
            raise ValueError(f"Av2DatasetConfig.targets must be one of {sorted(categories)}, got {self.targets!r}")
        config = super().sample_config(categories[self.targets] if min_track_category is None else min_track_category)
        if self.benchmark_targets and self.targets != "all":
            config.target_rule, config.benchmark_step = "benchmark", int(self.current_step)
        return config


class Av2SceneLoader:
    """Picklable ``parquet path -> (Scene, repair counts)`` for the process pool."""

    def __call__(self, ref: str) -> tuple[Scene, dict[str, int]]:
        from scgan_zoo.sources.argoverse2 import read_scenario

        scene, report = read_scenario(Path(ref))
        return scene, report.counts()


def av2_splits(root: Path, config: Av2DatasetConfig) -> dict[str, list[str]]:
    """Scenario parquet paths of ``root`` grouped into output splits (see `Av2DatasetConfig`)."""
    import hashlib

    from scgan_zoo.sources.argoverse2 import find_scenarios

    paths = find_scenarios(root)
    if not paths:
        raise FileNotFoundError(f"{root}: no Argoverse 2 scenarios (<id>/scenario_<id>.parquet) found")
    if config.split == "hash":
        paths = sorted(paths, key=lambda p: hashlib.sha1(p.parent.name.encode()).hexdigest())
        n_train, n_val, _ = split_counts(len(paths), config.val_fraction, config.test_fraction)
        groups = {"train": paths[:n_train], "val": paths[n_train : n_train + n_val], "test": paths[n_train + n_val :]}
    elif config.split == "by_folder":
        groups = {}
        for p in paths:
            parts = (root.name, *p.relative_to(root).parts[:-2])  # root itself may be a split folder
            split = next((config.split_map[x] for x in parts if x in config.split_map), config.default_split)
            groups.setdefault(split, []).append(p)
    elif config.split == "list":
        groups = listed_splits(root, paths, config.split_scenarios)
    else:
        raise ValueError(f"Av2DatasetConfig.split must be 'by_folder', 'hash' or 'list', got {config.split!r}")
    return {k: [str(p) for p in v] for k, v in groups.items()}


def listed_splits(root: Path, paths: list[Path], split_scenarios: dict[str, list[str]] | None) -> dict[str, list[Path]]:
    """``paths`` (scenario parquets, their folder named by the scenario id) grouped by ``split_scenarios``
    (split -> ids or unique id prefixes), in its order; an unknown split, a name matching no scenario or
    several, and a scenario named twice are errors naming the entry."""
    from scgan_zoo.data.codec import SPLITS

    if not split_scenarios:
        raise ValueError("Av2DatasetConfig.split_scenarios: split='list' needs the scenario ids of each split, "
                         "e.g. {train: [0a1e6f0a], val: [7fab2350], test: [adcf7d18]}")
    by_id = {p.parent.name: p for p in paths}
    groups: dict[str, list[Path]] = {}
    owner: dict[str, str] = {}
    for split, names in split_scenarios.items():
        if split not in SPLITS:
            raise ValueError(f"Av2DatasetConfig.split_scenarios: split {split!r} is none of {list(SPLITS)}")
        for name in names:
            hits = [i for i in by_id if i.startswith(str(name))] if name else []
            if len(hits) != 1:
                why = "matches no scenario" if not hits else f"matches {len(hits)} scenarios ({', '.join(sorted(hits))})"
                raise ValueError(f"Av2DatasetConfig.split_scenarios.{split}: {name!r} {why} under {root}")
            if hits[0] in owner:
                raise ValueError(f"Av2DatasetConfig.split_scenarios: scenario {hits[0]} is named in both "
                                 f"{owner[hits[0]]} and {split}")
            owner[hits[0]] = split
            groups.setdefault(split, []).append(by_id[hits[0]])
    return groups


def write_av2_dataset(root: Path, out: Path, config: Av2DatasetConfig, progress=None,
                      partition: tuple[int, int] | None = None, executor: str = "processes") -> dict[str, Any]:
    """Convert (or resume converting) the Argoverse 2 scenarios under ``root`` into shards at ``out``
    (``partition=(i, n)``: only that partition's shards, see `scgan_zoo.data.writer.write_dataset`)."""
    root = Path(root).resolve()
    refs = av2_splits(root, config)
    wc = WriteConfig(sample=config.sample_config(), scenes_per_shard=config.scenes_per_shard,
                     time_stride=config.time_stride, skip_bad=config.skip_bad, train_metric_data=config.train_metric_data)
    source = {"kind": "av2", "root": str(root), "split": config.split, "split_map": config.split_map,
              "default_split": config.default_split, "val_fraction": config.val_fraction,
              "test_fraction": config.test_fraction, "scenarios": sum(len(v) for v in refs.values())}
    if config.split == "list":
        source["split_scenarios"] = {k: [Path(p).parent.name for p in v] for k, v in refs.items()}
    return write_dataset(Path(out), refs, Av2SceneLoader(), wc, source, workers=config.workers, progress=progress,
                         partition=partition, executor=executor)


@dataclass
class EthUcyDatasetConfig:
    """What `write_eth_ucy_dataset` writes from one ETH/UCY leave-one-out scene folder
    (``<scene>/{train,val,test}/*.txt``): the Social-GAN windows (`scgan_zoo.data.windows`).

    Args:
        history_steps, history_dt, future_steps, future_dt: the `TimeLayout` (the benchmark's 8 observed
            and 12 predicted steps, 0.4 s apart, by default).
        max_neighbors: the window's other agents kept per sample (nearest first; zero-padded).
        raster_height, raster_width: the blank raster's size (there is no map; a small one keeps shards
            small, scene-encoding models still get an input of the shape they expect).
        scenes_per_shard: files whose samples go into one shard.
        time_stride: keep every n-th window (1 = every window, the benchmark's).
        workers: processes converting in parallel (0 or 1: in this process).
        skip_bad: drop and count bad lines (see `scgan_zoo.sources.eth_ucy`) instead of stopping.
        train_metric_data: also write the (empty) drivable entries into the train split.
    """

    history_steps: int = ETH_UCY_LAYOUT.history_steps
    history_dt: float = ETH_UCY_LAYOUT.history_dt
    future_steps: int = ETH_UCY_LAYOUT.future_steps
    future_dt: float = ETH_UCY_LAYOUT.future_dt
    max_neighbors: int = 64
    raster_height: int = 8
    raster_width: int = 8
    scenes_per_shard: int = 1
    time_stride: int = 1
    workers: int = 0
    skip_bad: bool = False
    train_metric_data: bool = False

    def sample_config(self) -> SampleConfig:
        return SampleConfig(
            raster=RasterGeometry(self.raster_height, self.raster_width, 1.0, (0, self.raster_width // 2)),
            drivable_field=RasterGeometry(2, 2, 1.0, (0, 1)),  # no map: a minimal +inf field
            max_neighbors=self.max_neighbors, min_speed=0.0, target_types=("pedestrian",),
            history_fade=False,
            time_layout=TimeLayout(self.history_steps, self.history_dt, self.future_steps, self.future_dt),
        )


class EthUcySceneLoader:
    """Picklable ``txt path -> (Scene, counts of dropped lines)`` for the process pool."""

    def __init__(self, skip_bad: bool = False) -> None:
        self.skip_bad = skip_bad

    def __call__(self, ref: str) -> tuple[Scene, dict[str, int]]:
        from scgan_zoo.sources.eth_ucy import read_eth_ucy

        scene, report = read_eth_ucy(Path(ref), skip_bad=self.skip_bad)
        return scene, dict(report.dropped)


def write_eth_ucy_dataset(root: Path, out: Path, config: EthUcyDatasetConfig, progress=None,
                          partition: tuple[int, int] | None = None, executor: str = "processes") -> dict[str, Any]:
    """Convert (or resume converting) one ETH/UCY leave-one-out scene folder into shards at ``out``."""
    from scgan_zoo.sources.eth_ucy import find_split_files

    root = Path(root).resolve()
    refs = {split: [str(p) for p in paths] for split, paths in find_split_files(root).items()}
    wc = WriteConfig(sample=config.sample_config(), scenes_per_shard=config.scenes_per_shard,
                     time_stride=config.time_stride, skip_bad=config.skip_bad, samples="windows",
                     train_metric_data=config.train_metric_data)
    source = {"kind": "eth_ucy", "root": str(root), "scene": root.name, "files": {k: len(v) for k, v in refs.items()}}
    return write_dataset(Path(out), refs, EthUcySceneLoader(config.skip_bad), wc, source, workers=config.workers,
                         progress=progress, partition=partition, executor=executor)


__all__ = ["Av2DatasetConfig", "write_av2_dataset", "EthUcyDatasetConfig", "write_eth_ucy_dataset", "SynthDatasetConfig", "write_synthetic_dataset", "split_counts", "default_drivable_field"]


# ----------------------------------------------------------------------------------------------- INTERACTION
@dataclass
class InteractionDatasetConfig(Av2DatasetConfig):
    """What `write_interaction_dataset` writes from an INTERACTION folder (`scgan_zoo.sources.interaction`):
    raw recordings (``recorded_trackfiles/<location>/vehicle_tracks_NNN.csv``, one scene each) and/or the
    INTERPRET challenge's ``<location>_{train,val}.csv`` (one scene per case). The time layout defaults to the
    challenge's (`schema.INTERACTION_LAYOUT`: 10 past states and 30 future points at 10 Hz).

    Splits as `Av2DatasetConfig` (``by_folder`` also reads a challenge file's ``_train`` / ``_val`` suffix;
    ``hash`` orders the scenes by the SHA-1 of their reference relative to the root). Targets: ``"all"``
    moving vehicles; ``"scored"`` the challenge's scored tracks (``track_to_predict``, or in train/val cases
    every vehicle observed over the whole case); ``"focal"`` the ``interesting_agent`` (test files only, not
    supported yet). Raw recordings mark no tracks, so they only take ``"all"``.

    Args:
        history_steps: past states per sample (the challenge's 10).
        history_dt: seconds between them (0.1).
        future_steps: future points per sample (the challenge's 30).
        future_dt: seconds between them (0.1).
        maps: folder of the ``<location>.osm`` maps (default: ``maps/`` in the nearest folder above each
            track file that has one).
        skip_bad: drop and count bad lines, skip (and record) scenes without a usable map and the test
            (``obs``) files, instead of stopping.

    ``current_step`` (from `Av2DatasetConfig`) is not used: INTERACTION's targets take the moving rule at every
    step of the case.
    """

    history_steps: int = INTERACTION_LAYOUT.history_steps
    history_dt: float = INTERACTION_LAYOUT.history_dt
    future_steps: int = INTERACTION_LAYOUT.future_steps
    future_dt: float = INTERACTION_LAYOUT.future_dt
    maps: str | None = None

    benchmark_targets: ClassVar[bool] = False  # the challenge's tracks, over every step of the case


class InteractionSceneLoader:
    """Picklable ``scene reference -> (Scene, counts of dropped lines and off-map points)`` for the process pool
    (the map's counts are the manifest's ``source.maps``, once per location)."""

    def __init__(self, maps: str | None = None, skip_bad: bool = False) -> None:
        self.maps, self.skip_bad = maps, skip_bad

    def __call__(self, ref: str) -> tuple[Scene, dict[str, int]]:
        from scgan_zoo.sources.interaction import read_scene

        scene, report = read_scene(ref, maps=self.maps, skip_bad=self.skip_bad)
        return scene, {k: v for k, v in report.counts().items() if k.startswith("tracks.")}


def interaction_splits(root: Path, config: InteractionDatasetConfig) -> tuple[dict[str, list[str]], dict[str, Any]]:
    """Scene references under ``root`` grouped into output splits, and what the plan found (per-location map
    counts, skipped files) for the manifest's ``source``."""
    import hashlib

    from scgan_zoo.sources.interaction import (
        InteractionError,
        cached_lanelet_map,
        challenge_split,
        find_track_files,
        location_of,
        map_path_for,
        scene_refs,
    )

    files = find_track_files(root)
    if not files:
        raise FileNotFoundError(f"{root}: no INTERACTION track files (recorded_trackfiles/<location>/vehicle_tracks_NNN.csv "
                                "or <location>_{train,val}.csv) found")
    info: dict[str, Any] = {"maps": {}, "skipped_files": {}}
    map_errors: dict[str, Exception] = {}
    refs: list[tuple[Path, str]] = []
    for f in files:
        try:
            if config.targets != "all" and challenge_split(f) is None:
                raise InteractionError(f, f"--targets {config.targets} needs the challenge's CSVs: raw recordings mark no "
                                       "scored or focal tracks (use --targets all)")
            location = location_of(f)
            if location not in info["maps"]:  # each map read once, here: a bad one stops before any shard
                try:
                    info["maps"][location] = asdict(cached_lanelet_map(map_path_for(f, config.maps))[1])
                except InteractionError as e:
                    info["maps"][location], map_errors[location] = {"error": str(e)}, e
            if location in map_errors:
                raise map_errors[location]
            refs += [(f, r) for r in scene_refs(f, config.skip_bad, focal=config.targets == "focal")]
        except InteractionError as e:
            if not config.skip_bad:
                raise
            info["skipped_files"][str(f.relative_to(root))] = str(e)
    for location, counts in info["maps"].items():  # manifest-ready: lists become their sizes
        info["maps"][location] = {k: (len(v) if isinstance(v, list) else v) for k, v in counts.items()}
    if config.split == "hash":
        refs.sort(key=lambda fr: hashlib.sha1(str(Path(fr[1]).relative_to(root)).encode()).hexdigest())
        n_train, n_val, _ = split_counts(len(refs), config.val_fraction, config.test_fraction)
        groups = {"train": refs[:n_train], "val": refs[n_train: n_train + n_val], "test": refs[n_train + n_val:]}
    elif config.split == "by_folder":
        groups = {}
        for f, r in refs:
            parts = (root.name, *f.relative_to(root).parts[:-1], challenge_split(f) or "")
            split = next((config.split_map[x] for x in parts if x in config.split_map), config.default_split)
            groups.setdefault(split, []).append((f, r))
    else:
        raise ValueError(f"InteractionDatasetConfig.split must be 'by_folder' or 'hash', got {config.split!r}")
    return {k: [r for _, r in v] for k, v in groups.items()}, info


def write_interaction_dataset(root: Path, out: Path, config: InteractionDatasetConfig, progress=None,
                              partition: tuple[int, int] | None = None, executor: str = "processes") -> dict[str, Any]:
    """Convert (or resume converting) the INTERACTION track files under ``root`` into shards at ``out``
    (``partition=(i, n)``: only that partition's shards, see `scgan_zoo.data.writer.write_dataset`)."""
    root = Path(root).resolve()
    refs, info = interaction_splits(root, config)
    wc = WriteConfig(sample=config.sample_config(), scenes_per_shard=config.scenes_per_shard,
                     time_stride=config.time_stride, skip_bad=config.skip_bad, train_metric_data=config.train_metric_data)
    source = {"kind": "interaction", "root": str(root), "maps_folder": config.maps, "split": config.split,
              "split_map": config.split_map, "default_split": config.default_split, "val_fraction": config.val_fraction,
              "test_fraction": config.test_fraction, "scenes": sum(len(v) for v in refs.values()), **info}
    for f, why in info["skipped_files"].items():
        if progress is not None:
            progress(f"skipped {f}: {why}")
    return write_dataset(Path(out), refs, InteractionSceneLoader(config.maps, config.skip_bad), wc, source,
                         workers=config.workers, progress=progress, partition=partition, executor=executor)


__all__ += ["InteractionDatasetConfig", "write_interaction_dataset"]
