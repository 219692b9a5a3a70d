"""What a dataset is: its shard plan, the records of finished shards, partitions and the manifest.

Layout of a dataset folder ``OUT`` (`scgan_zoo.data.writer.write_dataset` writes it)::

    OUT/manifest.json                      counts per split, config, schema version, skipped counts
    OUT/plan.json                          every shard's split, index and scene references (+ digest)
    OUT/{train,val,test}/shard-NNNNNN.tar  the samples (keys of `scgan_zoo.schema`)
    OUT/{train,val,test}/shard-NNNNNN.json the shard's sample count and scene ids (written after the tar)
    OUT/partitions/part-I-of-N.json        with ``--partition``: what partition I wrote (`merge_dataset`)

Each shard holds the samples of a fixed group of scenes (`plan_shards`), so a shard's content depends
only on the source, the config and the shard index; a shard is done when both its ``.tar`` and
``.json`` exist (`shard_done`). The manifest is written with ``complete: false`` before any shard and
completed from the shard records at the end, so `read_manifest` refuses a dataset whose writing did not
finish.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from scgan_zoo.io import atomic_write_json
from scgan_zoo.schema import READABLE_SCHEMA_VERSIONS, SCHEMA_VERSION, SampleConfig, eligibility_of


@dataclass
class ShardJob:
    """One shard: which scene references of a source go into ``split/shard-index``."""

    split: str
    index: int
    scene_refs: list[Any]

    @property
    def name(self) -> str:
        return f"shard-{self.index:06d}"

    def files(self, out: Path) -> tuple[Path, Path]:
        """The shard's ``.tar`` and its record ``.json`` in the dataset folder ``out``."""
        folder = Path(out) / self.split
        return folder / f"{self.name}.tar", folder / f"{self.name}.json"


@dataclass
class WriteConfig:
    """How a dataset is laid out into shards (recorded in the manifest)."""

    sample: SampleConfig = field(default_factory=SampleConfig)
    scenes_per_shard: int = 8
    time_stride: int = 1
    skip_bad: bool = False
    samples: str = "map"  # "map": `SampleBuilder` (maps, moving targets); "windows": `WindowSampleBuilder` (crowds)
    train_metric_data: bool = False  # write `schema.METRIC_KEYS` into the train split too (val/test always have them)


def split_has_metric_data(split: str, config: WriteConfig) -> bool:
    """Whether ``split``'s shards carry the keys only the metrics read (`schema.METRIC_KEYS`)."""
    return split != "train" or config.train_metric_data


def plan_shards(refs_by_split: dict[str, Sequence[Any]], scenes_per_shard: int) -> list[ShardJob]:
    """Group each split's scene references, in order, into shards of ``scenes_per_shard``."""
    if scenes_per_shard < 1:
        raise ValueError(f"scenes_per_shard must be >= 1, got {scenes_per_shard}")
    jobs = []
    for split, refs in refs_by_split.items():
        for i in range(0, len(refs), scenes_per_shard):
            jobs.append(ShardJob(split, i // scenes_per_shard, list(refs[i : i + scenes_per_shard])))
    return jobs


def partition_jobs(jobs: list[ShardJob], index: int, count: int) -> list[ShardJob]:
    """The planned shards ``k`` with ``k % count == index`` (partition ``index`` of ``count``)."""
    if count < 1 or not 0 <= index < count:
        raise ValueError(f"partition must be in [0, num_partitions = {count}), got {index}")
    return [j for k, j in enumerate(jobs) if k % count == index]


def shard_done(out: Path, job: ShardJob) -> bool:
    tar, record = job.files(out)
    return tar.is_file() and record.is_file()


def human_bytes(n: float) -> str:
    """``1.2 GB``, ``340 MB``, ``12 kB``: decimal units, for messages."""
    for unit, size in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{int(n)} B"


# --------------------------------------------------------------------------- plan and manifest
def config_dict(config: WriteConfig) -> dict[str, Any]:
    """``config`` as the JSON the manifest records (geometries and layouts as their dicts)."""
    d = asdict(config)
    d["sample"]["raster"] = config.sample.raster.to_dict()
    d["sample"]["drivable_field"] = config.sample.drivable_field.to_dict()
    d["sample"]["target_types"] = list(config.sample.target_types)
    d["sample"]["time_layout"] = config.sample.time_layout.to_dict()
    return json.loads(json.dumps(d))


def plan_info(source_info: dict[str, Any], config: WriteConfig) -> dict[str, Any]:
    """What identifies a dataset: its source, write config and schema version (in manifest and plan)."""
    return {"source": source_info, "write_config": config_dict(config), "schema_version": SCHEMA_VERSION}


def begin_manifest(out: Path, info: dict[str, Any]) -> None:
    """Refuse a folder that holds a dataset of another source/config; else write the manifest of a dataset
    being written (``complete: false``, so that a resumed run can check its plan)."""
    path = Path(out) / "manifest.json"
    if path.is_file():
        old = json.loads(path.read_text())
        if {k: old.get(k) for k in info} != json.loads(json.dumps(info)):
            raise ValueError(
                f"{path}: an existing dataset with a different source/config is there; "
                "choose another --out folder or delete it"
            )
    atomic_write_json(path, {**info, "complete": False})


def write_plan(out: Path, info: dict[str, Any], jobs: list[ShardJob], refs_by_split: dict[str, Sequence[Any]],
               config: WriteConfig) -> str:
    """Write ``plan.json`` (or check the one there) and return its digest."""
    plan = {**json.loads(json.dumps(info)),
            "splits": {split: [str(r) for r in refs] for split, refs in refs_by_split.items()},
            "jobs": [{"split": j.split, "index": j.index, "scene_refs": [str(r) for r in j.scene_refs]} for j in jobs],
            "metric_data": {split: split_has_metric_data(split, config) for split in refs_by_split}}
    digest = hashlib.sha256(json.dumps(plan, sort_keys=True).encode()).hexdigest()
    path = Path(out) / "plan.json"
    if path.is_file():
        old = json.loads(path.read_text())
        if old.get("digest") != digest:
            raise ValueError(f"{path}: another plan (other scenes, splits or settings) was written into {out}; "
                             "use the same command for every partition, or another --out folder")
    else:
        atomic_write_json(path, {**plan, "digest": digest})
    return digest


def write_partition_record(out: Path, digest: str, partition: tuple[int, int], jobs: Sequence[ShardJob],
                           seconds: float) -> dict[str, Any]:
    """Record that partition ``(i, n)`` wrote ``jobs`` (``partitions/part-<i>-of-<n>.json``); returns the record."""
    i, n = partition
    marker = {"digest": digest, "partition": i, "num_partitions": n, "shards": [f"{j.split}/{j.name}" for j in jobs],
              "seconds_this_run": seconds}
    atomic_write_json(Path(out) / "partitions" / f"part-{i}-of-{n}.json", marker)
    return marker


def write_manifest(out: Path, info: dict[str, Any], jobs: list[ShardJob], refs_by_split: dict[str, Sequence[Any]],
                   config: WriteConfig, elapsed: float) -> dict[str, Any]:
    """The complete manifest of a dataset whose shards are all written; returns it."""
    metric = {split: split_has_metric_data(split, config) for split in refs_by_split}
    manifest = _assemble_manifest(Path(out), info, jobs, refs_by_split, metric, elapsed)
    atomic_write_json(Path(out) / "manifest.json", manifest)
    return manifest


def merge_dataset(out: Path) -> dict[str, Any]:
    """The manifest of a dataset written in partitions (``write_dataset(partition=...)``): every planned
    shard must be there and every partition's record must carry the plan's digest; returns the manifest.
    Errors name the missing shards and the partitions they belong to."""
    out = Path(out)
    path = out / "plan.json"
    if not path.is_file():
        raise FileNotFoundError(f"{out}: no plan.json (not a dataset written with --partition)")
    plan = json.loads(path.read_text())
    jobs = [ShardJob(j["split"], j["index"], j["scene_refs"]) for j in plan["jobs"]]
    markers = [json.loads(p.read_text()) for p in sorted((out / "partitions").glob("part-*-of-*.json"))]
    wrong = [m["partition"] for m in markers if m["digest"] != plan["digest"]]
    if wrong:
        raise ValueError(f"{out}: partitions {wrong} were written with another plan than {path}")
    missing = [j for j in jobs if not shard_done(out, j)]
    if missing:
        counts = {m["num_partitions"] for m in markers} or {None}
        n = counts.pop() if len(counts) == 1 else None
        where = "" if n is None else f" (partitions {sorted({jobs.index(j) % n for j in missing})} of {n})"
        names = ", ".join(f"{j.split}/{j.name}" for j in missing[:5])
        raise ValueError(f"{out}: {len(missing)} of {len(jobs)} shards are not written yet{where}: {names}"
                         f"{' ...' if len(missing) > 5 else ''}")
    info = {k: plan[k] for k in ("source", "write_config", "schema_version")}
    refs = plan["splits"]
    seconds = sum(m.get("seconds_this_run", 0.0) for m in markers)
    manifest = _assemble_manifest(out, info, jobs, refs, plan["metric_data"], seconds)
    atomic_write_json(out / "manifest.json", manifest)
    return manifest


def _assemble_manifest(out: Path, info: dict[str, Any], jobs: list[ShardJob], refs_by_split: Mapping[str, Sequence[Any]],
                       metric_data: Mapping[str, bool], elapsed: float) -> dict[str, Any]:
    """The complete manifest from the finished shards' records."""
    manifest = {**info, "complete": True, "splits": {}, "seconds_this_run": elapsed}
    eligibility = eligibility_of((info.get("write_config") or {}).get("sample") or {})
    for split in refs_by_split:
        shards, n, skipped, skipped_samples, status, repairs = [], 0, [], [], {}, {}
        futures = {"all": 0, "some": 0, "none": 0}
        for j in (j for j in jobs if j.split == split):
            st = json.loads(j.files(out)[1].read_text())
            shards.append({"name": f"{j.name}.tar", "samples": st["samples"]})
            n += st["samples"]
            skipped += st["skipped_scenes"]
            skipped_samples += st.get("skipped_samples", [])
            for k, v in st["drivable_status"].items():
                status[k] = status.get(k, 0) + v
            for k, v in st.get("repairs", {}).items():
                repairs[k] = repairs.get(k, 0) + v
            for k, v in st.get("future_observed", {"all": st["samples"]}).items():
                futures[k] += v
        manifest["splits"][split] = {
            "samples": n,
            "scenes": len(refs_by_split[split]) - len(skipped),
            "shards": shards,
            "skipped_scenes": skipped,
            "skipped_samples": skipped_samples,
            "drivable_status": status,
            "repairs": repairs,
            "metric_data": bool(metric_data[split]),
            "eligibility": eligibility,
            "future_observed": futures,
        }
    return manifest


def split_eligibility(manifest: Mapping[str, Any], split: str) -> dict[str, Any]:
    """The target rule ``split`` was written with (`schema.SampleConfig.eligibility`): the manifest's entry, or
    for a manifest written before it was recorded, the one its write config implies."""
    entry = manifest.get("splits", {}).get(split, {}).get("eligibility")
    return entry if entry is not None else eligibility_of((manifest.get("write_config") or {}).get("sample") or {})


def split_future_observed(manifest: Mapping[str, Any], split: str) -> dict[str, int]:
    """How many samples of ``split`` have ``all``, ``some`` or ``none`` of their future observed; a manifest written
    before this was counted is of the "moving" rule, whose samples all have their whole future."""
    info = manifest.get("splits", {}).get(split, {})
    return dict(info.get("future_observed") or {"all": int(info.get("samples", 0)), "some": 0, "none": 0})


def split_scenes(root: Path, manifest: Mapping[str, Any], split: str) -> tuple[list[str], list[dict[str, Any]]]:
    """``(scene ids, skipped scenes)`` of ``split``, from its shard records: the ids of every scene converted, in
    plan order, and the ``{"ref", "error"}`` of each one the conversion skipped (``skip_bad``)."""
    ids: list[str] = []
    skipped: list[dict[str, Any]] = []
    for shard in manifest.get("splits", {}).get(split, {}).get("shards", []):
        path = Path(root) / split / (Path(shard["name"]).stem + ".json")
        try:
            record = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise ValueError(f"{path}: unreadable shard record ({e})") from e
        ids += [str(i) for i in record.get("scenes", [])]
        skipped += record.get("skipped_scenes", [])
    return ids, skipped


def read_manifest(root: Path) -> dict[str, Any]:
    """Load ``root/manifest.json`` with a clear error when it is missing or incomplete."""
    path = Path(root) / "manifest.json"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no manifest; write the dataset first (python -m scgan_zoo data ...)")
    try:
        m = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: corrupt manifest: {e}") from e
    if not m.get("complete"):
        raise ValueError(f"{path}: dataset writing did not finish; rerun the same `data` command to resume")
    if m.get("schema_version") not in READABLE_SCHEMA_VERSIONS:
        raise ValueError(
            f"{path}: schema_version {m.get('schema_version')} is not readable (this version reads "
            f"{', '.join(map(str, READABLE_SCHEMA_VERSIONS))}); rebuild the dataset with this version "
            "(`python -m scgan_zoo data ...`)"
        )
    return m
