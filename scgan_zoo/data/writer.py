"""Writing a dataset: shard files, the plan's execution (inline, process pool or Ray), the disk check.

`write_dataset` plans the shards (`scgan_zoo.data.manifest`), writes the ones not done yet and then the
manifest. Every file is written to a temporary name and renamed when complete (`scgan_zoo.io`), so a
rerun after a kill skips finished shards, rewrites missing ones and never leaves a half-written tar under
a final name. The shards run on one `ShardExecutor` (`make_executor`: in this process, a process pool or
Ray tasks), chosen and checked before anything is written; all of them give the same bytes.
"""

from __future__ import annotations

import functools
import io
import logging
import multiprocessing
import shutil
import tarfile
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from scgan_zoo.data.codec import encode_sample
from scgan_zoo.data.manifest import (
    ShardJob,
    WriteConfig,
    begin_manifest,
    human_bytes,
    partition_jobs,
    plan_info,
    plan_shards,
    shard_done,
    split_has_metric_data,
    write_manifest,
    write_partition_record,
    write_plan,
)
from scgan_zoo.io import atomic_path, atomic_write_json, remove_stale_temps
from scgan_zoo.processes import interrupts_deferred, terminate_pool, worker_initializer
from scgan_zoo.scene import Scene

log = logging.getLogger(__name__)

SceneLoader = Callable[[Any], "Scene | tuple[Scene, dict[str, int]]"]
SampleExtras = Callable[[int, int, dict[str, Any]], dict[str, Any]]
"""``(actor, t, sample) -> entries`` added to each sample of one scene (e.g. the synthetic world's oracle)."""
ShardRecord = dict[str, Any]
"""What `build_shard` returns: the shard's split and name and its record (samples, scenes, skips, seconds)."""


def write_shard(path: Path, samples: Iterable[dict[str, Any]]) -> int:
    """Write encoded samples to a tar at ``path`` atomically; returns the number written."""
    n = 0
    with atomic_path(path) as tmp, open(tmp, "wb") as f, tarfile.open(fileobj=f, mode="w") as tar:
        for s in samples:
            key = s["__key__"]
            for k, v in s.items():
                if k.startswith("__"):
                    continue
                info = tarfile.TarInfo(f"{key}.{k}")
                info.size, info.mtime, info.mode = len(v), 0, 0o444
                tar.addfile(info, io.BytesIO(v))
            n += 1
    return n


def future_observed(future_valid: Any) -> str:
    """``"all"``, ``"some"`` or ``"none"``: how much of a sample's future (``future_valid [T]``) is observed."""
    valid = np.asarray(future_valid, dtype=bool)
    return "all" if valid.all() else "some" if valid.any() else "none"


def sample_extras(load_scene: SceneLoader, ref: Any, scene: Scene, split: str) -> SampleExtras | None:
    """What a scene loader adds to the samples of ``scene`` in ``split``: its ``sample_extras(ref, scene, split)``
    where it has that method (`scgan_zoo.data.build.SyntheticSceneLoader`: the oracle in val/test), else None."""
    hook = getattr(load_scene, "sample_extras", None)
    return None if hook is None else hook(ref, scene, split)


def build_shard(job: ShardJob, out: str, load_scene: SceneLoader, cfg: WriteConfig) -> ShardRecord:
    """Build and write one shard and its record (top level so that it pickles for process pools and Ray)."""
    from scgan_zoo.data.samples import SampleBuilder, eligible_targets
    from scgan_zoo.data.windows import WindowSampleBuilder

    tar_path, json_path = job.files(Path(out))
    t0 = time.perf_counter()
    stats: dict[str, Any] = {"scenes": [], "skipped_scenes": [], "skipped_samples": [], "samples": 0,
                             "drivable_status": {}, "repairs": {}, "future_observed": {"all": 0, "some": 0, "none": 0}}

    def samples() -> Iterable[dict[str, Any]]:
        for ref in job.scene_refs:
            try:
                scene = load_scene(ref)
                if isinstance(scene, tuple):  # (Scene, repair counts) from sources that repair input
                    scene, repairs = scene
                    for k, v in repairs.items():
                        stats["repairs"][k] = stats["repairs"].get(k, 0) + v
                if cfg.samples == "windows":
                    builder = WindowSampleBuilder(scene, cfg.sample)
                    targets = builder.targets(cfg.time_stride)
                else:
                    builder = SampleBuilder(scene, cfg.sample)
                    targets = eligible_targets(scene, cfg.sample, cfg.time_stride)
                extras = sample_extras(load_scene, ref, scene, job.split)
            except Exception as e:  # noqa: BLE001 - reported or re-raised below
                if not cfg.skip_bad:
                    raise
                log.warning("skipping scene %s: %s", ref, e)
                stats["skipped_scenes"].append({"ref": str(ref), "error": str(e)})
                continue
            stats["scenes"].append(scene.scene_id)
            metric_data = split_has_metric_data(job.split, cfg)
            for actor, t in targets:
                try:
                    s = builder.build(actor, t, metric_data=metric_data)
                    if extras is not None:
                        s.update(extras(actor, t, s))
                except Exception as e:  # noqa: BLE001 - reported or re-raised
                    if not cfg.skip_bad:
                        raise RuntimeError(f"scene {scene.scene_id} ({ref}), actor {scene.tracks.ids[actor]}, "
                                           f"step {t}: building the sample failed: {e}") from e
                    log.warning("skipping sample %s/%s@%d: %s", scene.scene_id, scene.tracks.ids[actor], t, e)
                    stats["skipped_samples"].append({"scene": scene.scene_id, "actor": scene.tracks.ids[actor],
                                                     "timestep": int(t), "error": str(e)})
                    continue
                st = s["meta"]["drivable_status"]
                stats["drivable_status"][st] = stats["drivable_status"].get(st, 0) + 1
                stats["future_observed"][future_observed(s["future_valid"])] += 1
                yield encode_sample(s)

    stats["samples"] = write_shard(tar_path, samples())
    stats["seconds"] = time.perf_counter() - t0
    atomic_write_json(json_path, stats)
    return {"split": job.split, "name": job.name, **stats}


# --------------------------------------------------------------------------- executors
class ShardExecutor(ABC):
    """Runs shard jobs: ``run(work, jobs, done)`` calls ``work(job)`` for every job (in order or not) and
    ``done(record)`` in this process as each one finishes; an exception stops the rest and is raised.
    ``label`` is appended to progress lines."""

    label = ""

    @abstractmethod
    def run(self, work: Callable[[ShardJob], ShardRecord], jobs: Sequence[ShardJob],
            done: Callable[[ShardRecord], None]) -> None: ...


class InlineExecutor(ShardExecutor):
    """The jobs in this process, one by one."""

    def run(self, work: Callable[[ShardJob], ShardRecord], jobs: Sequence[ShardJob],
            done: Callable[[ShardRecord], None]) -> None:
        for job in jobs:
            done(work(job))


class PoolExecutor(ShardExecutor):
    """A pool of ``workers`` local processes (a single job runs in this process)."""

    def __init__(self, workers: int) -> None:
        self.workers = workers

    def run(self, work: Callable[[ShardJob], ShardRecord], jobs: Sequence[ShardJob],
            done: Callable[[ShardRecord], None]) -> None:
        if len(jobs) < 2:
            InlineExecutor().run(work, jobs, done)
            return
        # Workers die with this process and leave Ctrl-C to it (scgan_zoo.processes); on any exception
        # here, KeyboardInterrupt included, the pool is stopped at once (`write_dataset` then removes the
        # workers' partial shards): only complete shards stay, and a rerun resumes.
        pool = None
        try:
            with interrupts_deferred():  # a Ctrl-C while forking would be lost in the fork handlers
                pool = multiprocessing.Pool(processes=self.workers, initializer=worker_initializer())
            for record in pool.imap(work, jobs):
                done(record)
            pool.close()
            pool.join()
        except BaseException:
            if pool is not None:
                terminate_pool(pool)
            raise


def _call(work: Callable[[ShardJob], ShardRecord], job: ShardJob) -> ShardRecord:
    return work(job)


class RayExecutor(ShardExecutor):
    """Ray tasks, on the cluster ``ray.init()`` finds (``RAY_ADDRESS`` or a running local one), else a local
    Ray; every task needs the sources and the output folder at the same paths (a shared file system). A
    failed task raises here; the shards already written stay for a rerun."""

    label = " (ray)"

    def __init__(self) -> None:
        try:
            import ray  # noqa: F401 - checked before any work
        except ImportError as e:
            raise ImportError("executor='ray' needs Ray: pip install 'scgan-zoo[ray]'") from e

    def run(self, work: Callable[[ShardJob], ShardRecord], jobs: Sequence[ShardJob],
            done: Callable[[ShardRecord], None]) -> None:
        if not jobs:
            return
        import ray

        if not ray.is_initialized():
            ray.init(include_dashboard=False, log_to_driver=False)
        task = ray.remote(_call)
        pending = [task.remote(work, j) for j in jobs]
        while pending:
            finished, pending = ray.wait(pending, num_returns=1)
            done(ray.get(finished[0]))


EXECUTORS = ("processes", "ray")


def make_executor(executor: str | ShardExecutor, workers: int = 0) -> ShardExecutor:
    """The executor named ``executor``: ``"processes"`` (a pool of ``workers`` processes when ``workers > 1``,
    else this process) or ``"ray"`` (``workers`` unused; Ray must be installed); an executor passes through.
    Raises before anything runs for another name."""
    if isinstance(executor, ShardExecutor):
        return executor
    if executor not in EXECUTORS:
        raise ValueError(f"executor must be 'processes' or 'ray', got {executor!r}")
    if executor == "ray":
        return RayExecutor()
    return PoolExecutor(workers) if workers > 1 else InlineExecutor()


# --------------------------------------------------------------------------- disk check
class InsufficientDiskError(OSError):
    """The dataset being written would not fit on the free disk space of its folder."""


def check_space(out: Path, measured: Sequence[tuple[ShardJob, dict[str, Any]]], todo: Sequence[ShardJob],
                config: WriteConfig, workers: int, say: Callable[[str], None], margin: float = 0.9) -> None:
    """Extrapolate the size and time of ``todo`` from written shards (per scene); report them and raise
    `InsufficientDiskError` if the rest needs more than ``margin`` of the free space at ``out``.

    ``measured`` holds one written shard of each kind in ``todo``: lean training shards
    (`split_has_metric_data` False) are several times smaller than the full validation/test ones, so each
    kind is extrapolated from its own shard."""
    rates: dict[bool, tuple[float, float]] = {}  # full? -> (bytes, seconds) per scene
    for job, result in measured:
        scenes = max(1, len(job.scene_refs))
        size = job.files(Path(out))[0].stat().st_size
        rates[split_has_metric_data(job.split, config)] = (size / scenes, result["seconds"] / scenes)
    need = seconds = 0.0
    for j in todo:
        per_scene_bytes, per_scene_s = rates[split_has_metric_data(j.split, config)]
        need += per_scene_bytes * len(j.scene_refs)
        seconds += per_scene_s * len(j.scene_refs)
    seconds /= max(1, min(workers, len(todo)))
    scenes = sum(len(j.scene_refs) for j in todo)
    free = shutil.disk_usage(out).free
    on = "the first shard" if len(measured) == 1 else "the first shard of each kind (lean training, full val/test)"
    say(f"the remaining {len(todo)} shards ({scenes} scenes) need about {human_bytes(need)} and "
        f"{seconds / 60:.1f} min with {max(1, workers)} worker(s), measured on {on}; {human_bytes(free)} free")
    if need > margin * free:
        raise InsufficientDiskError(
            f"{out}: the dataset needs about {human_bytes(need)} more but only {human_bytes(free)} are free there. "
            "Write fewer scenes (`data synth --scenes N`, or `--data.synthetic.scenes N` for fit), a smaller raster "
            "or distance field, or choose a folder on a larger disk (`--out`, `--data.root`); the shards written so "
            "far are kept and a rerun with the same settings resumes."
        )


# --------------------------------------------------------------------------- the dataset
def write_dataset(
    out: Path,
    refs_by_split: dict[str, Sequence[Any]],
    load_scene: SceneLoader,
    config: WriteConfig,
    source_info: dict[str, Any],
    workers: int = 0,
    progress: Callable[[str], None] | None = None,
    partition: tuple[int, int] | None = None,
    executor: str | ShardExecutor = "processes",
) -> dict[str, Any]:
    """Write (or finish writing) a sharded dataset and its manifest; returns the manifest.

    ``load_scene(ref)`` turns a scene reference (a seed, a path) into a `Scene`; it must be
    picklable when ``workers > 1``. Finished shards of an earlier run with the same plan are kept.

    ``partition=(i, n)`` writes only the planned shards ``k`` with ``k % n == i`` (one scheduler task of
    n, e.g. a SLURM array task; any machines that share ``out``), records that in
    ``partitions/part-<i>-of-<n>.json`` and writes no manifest: `merge_dataset` does, once every
    partition is done. The plan (``plan.json``: every shard's split, index and scene references) is
    the same for every partition and checked, so partitions of different sources or settings refuse
    to mix. A one-process run and the merged partitions give the same shards byte for byte.

    ``executor`` (`make_executor`): ``"processes"`` (``workers`` processes), ``"ray"`` (Ray tasks; ``workers``
    is then unused) or a `ShardExecutor`. Same shards again.

    With more than one shard to write, the first one of each kind (lean training, full val/test) is
    written in this process and measured: the expected size and time of the rest are reported
    (`progress`), and a dataset that would not fit on the free disk is refused (`InsufficientDiskError`,
    the measured shards are kept for a resume) before anything more is written.
    """
    run_on = make_executor(executor, workers)
    out = Path(out)
    info = plan_info(source_info, config)
    begin_manifest(out, info)
    for split in refs_by_split:
        (out / split).mkdir(parents=True, exist_ok=True)
        # Temporary files of a run killed before its rename (SIGKILL skips cleanup) are garbage;
        # those of a writer still running on this machine are not.
        remove_stale_temps(out / split)
    remove_stale_temps(out)

    jobs = plan_shards(refs_by_split, config.scenes_per_shard)
    digest = write_plan(out, info, jobs, refs_by_split, config)
    mine = jobs if partition is None else partition_jobs(jobs, *partition)
    todo = [j for j in mine if not shard_done(out, j)]
    say = progress or (lambda msg: log.info(msg))
    part = "" if partition is None else f" (partition {partition[0]} of {partition[1]}: {len(mine)} of them)"
    say(f"{len(jobs)} shards planned{part}, {len(mine) - len(todo)} already done, writing {len(todo)}")
    t0 = time.perf_counter()
    work = functools.partial(build_shard, out=str(out), load_scene=load_scene, cfg=config)
    total, written = len(todo), [0]

    def done(r: ShardRecord, label: str = run_on.label) -> None:
        written[0] += 1
        say(f"[{written[0]}/{total}] {r['split']}/{r['name']}: {r['samples']} samples{label}")

    if len(todo) > 1:
        # the first shard of each kind (lean training / full val and test) is written and measured
        kinds = {split_has_metric_data(j.split, config): j for j in reversed(todo)}
        first = sorted(kinds.values(), key=todo.index)
        todo = [j for j in todo if j not in first]
        measured = []
        for job in first:
            r = work(job)
            done(r, label="")
            measured.append((job, r))
        if todo:
            check_space(out, measured, todo, config, workers, say)
    try:
        run_on.run(work, todo, done)
    except BaseException:
        for split in refs_by_split:  # partial shards of stopped workers
            remove_stale_temps(out / split)
        raise
    elapsed = time.perf_counter() - t0
    if partition is not None:
        return write_partition_record(out, digest, partition, mine, elapsed)
    return write_manifest(out, info, jobs, refs_by_split, config, elapsed)
