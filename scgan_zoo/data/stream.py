"""Shards -> `Batch` streams: `ShardStream` reads, splits, shuffles, decodes and collates; `ResumableLoader`
is the DataLoader over it that Lightning checkpoints.

Reading uses webdataset's tar/URL layer (local paths, ``pipe:`` URLs and every scheme `webdataset.gopen`
knows); splitting, shuffling, epoch length and resumption are done here, deterministically:

* **Slots.** Every (DDP rank, dataloader worker) pair is one *slot*. With at least as many shards as
  slots, slot ``s`` reads shards ``perm[s::slots]`` of a per-epoch permutation (the same on every rank);
  with fewer shards than slots (tiny data), every slot reads all shards and keeps every
  ``slots``-th sample instead. Either way the slots see disjoint samples, and no shard count is an error
  (webdataset's own node splitter refuses multi-node and errors on too few shards; we avoid both).
* **Training epochs** have a fixed length so ranks stay in step: ``len(loader)`` =
  ``max(1, train_samples // (world_size * batch_size))`` batches per rank (or ``epoch_batches``), spread
  over the workers; a slot that exhausts its shards starts another (reshuffled) pass over them.
  Samples are shuffled with a buffer of ``shuffle_buffer`` samples; all randomness derives from
  ``(seed, epoch, slot)``.
* **Resumption.** The training loader is stateful (``state_dict``/``load_state_dict``, saved by Lightning
  in checkpoints): it records the epoch and the batches consumed, and a resumed run skips exactly those
  raw samples before decoding, so it continues the same data stream rather than restarting the epoch.
* **Evaluation** (val/test/predict) is one ordered pass; the last batch may be short.
* **Window batches** (``batch_by="window"``, training only): the samples of one window (``meta["window"]``, the
  consecutive samples of a shard that share it: `scgan_zoo.data.windows` writes a window's samples together)
  move as one unit through the slot split, the shuffle buffer (which then counts windows) and the batching: a
  batch is ``batch_size`` whole windows (so its sample count varies, as sgan's batches of sequences do), an
  epoch ``windows // (world_size * batch_size)`` batches (``window_counts`` per shard, `count_windows`), and
  a resumed run skips whole windows. Evaluation batches stay per sample (the metrics group by window).
* **Bad data.** A sample that cannot be decoded, or whose arrays have another dtype or shape than the
  dataset's (`schema.check_sample_arrays`, shapes from the manifest) or non-finite values, is logged with
  its shard and key and skipped (`scgan_zoo.data.codec.decode_sample` checks it, once); a shard that
  cannot be read to its end (truncated, garbage) is logged and the samples it lost are counted from the
  manifest. The counts (samples, shards) are shared by the loader's workers and reported once per pass
  over a split, when it ends. ``strict=True`` raises instead, naming the shard, key and field.

Batches are `scgan_zoo.batch.Batch` objects, made once in `collate`. To keep worker-to-main-process
traffic small the loader yields ``raster`` as uint8 [B, 3, H, W] and the distance field as float16; the
datamodule's ``on_after_batch_transfer`` turns them into float32 (`Batch.to_float`) on the target device.
"""

from __future__ import annotations

import itertools
import json
import logging
import math
import multiprocessing
import random
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import torch
import webdataset as wds
from torch.utils.data import DataLoader, IterableDataset, get_worker_info

from scgan_zoo.batch import Batch
from scgan_zoo.data.codec import decode_sample, sample_name
from scgan_zoo.processes import worker_initializer
from scgan_zoo.schema import KEYS, ORACLE_KEYS, SEGMENT_COLUMNS, SampleShapes

log = logging.getLogger(__name__)


ARRAY_KEYS = ("history", "history_valid", "future", "future_valid", "neighbors", "neighbors_valid")


def samples_of(url: str, handler: Any) -> Iterator[dict[str, Any]]:
    """The raw samples (dicts of bytes per key) of one tar shard."""
    return wds.tariterators.tarfile_samples(iter([{"url": url}]), handler=handler)


def window_of(raw: dict[str, Any]) -> str:
    """The window a raw (undecoded) sample belongs to: its ``meta["window"]``, kept as ``raw["__window__"]``
    (which survives the in-memory cache dropping the bytes). ``ValueError`` naming the sample without one."""
    if "__window__" not in raw:
        try:
            window = json.loads(raw["meta.json"]).get("window")
        except (KeyError, json.JSONDecodeError, UnicodeDecodeError) as e:
            raise ValueError(f"sample {sample_name(raw)}: meta.json unreadable for window batches ({e})") from None
        if window is None:
            raise ValueError(f'sample {sample_name(raw)}: no meta["window"]; batch_by="window" needs windowed data '
                             "(e.g. `data ethucy`)")
        raw["__window__"] = str(window)
    return raw["__window__"]


def group_windows(raws: Iterator[dict[str, Any]]) -> Iterator[list[dict[str, Any]]]:
    """Consecutive raw samples of the same window (`window_of`) as lists."""
    group: list[dict[str, Any]] = []
    for r in raws:
        if group and window_of(r) != window_of(group[0]):
            yield group
            group = []
        window_of(r)
        group.append(r)
    if group:
        yield group


def count_windows(url: str) -> int:
    """The windows of one shard (`group_windows` over its samples; reads the shard)."""
    return sum(1 for _ in group_windows(samples_of(url, wds.handlers.reraise_exception)))


def collate(samples: list[dict[str, Any]]) -> Batch:
    """Decoded samples -> `Batch` (raster uint8 [B, 3, H, W], arrays stacked, geometries from ``meta``).

    Samples decoded without the metric keys (`schema.TRAINING_KEYS`) give batches without the
    drivable data; the oracle (`schema.ORACLE_KEYS`) is in the batch when every sample has it.
    """
    batch: dict[str, Any] = {
        "raster": torch.from_numpy(np.stack([s["raster"] for s in samples])).permute(0, 3, 1, 2).contiguous()
    }
    for k in ARRAY_KEYS:
        shapes = [np.shape(s[k]) for s in samples]
        if len(set(shapes)) > 1:  # samples made elsewhere (decode_sample holds shard data to the manifest)
            common = max(set(shapes), key=shapes.count)
            odd = [sample_name(s) for s, sh in zip(samples, shapes, strict=True) if sh != common]
            raise ValueError(f"collate: {k} has shape {list(common)} in most samples but not in {odd}")
        batch[k] = torch.from_numpy(np.stack([s[k] for s in samples]))
    if "drivable_dist" in samples[0]:
        batch.update(collate_drivable(samples))
        batch["drivable"] = [s["drivable"] for s in samples]
    if all("oracle_futures" in s for s in samples):
        batch.update(collate_oracle(samples))
    batch["meta"] = [s["meta"] for s in samples]
    return Batch.from_dict(batch)


def collate_oracle(samples: list[dict[str, Any]]) -> dict[str, torch.Tensor]:
    """``oracle_futures`` [B, J, T, 2] and ``oracle_weights`` [B, J]: each sample's J_i futures, padded to the
    largest J with zero futures of weight 0."""
    J = max(len(s["oracle_weights"]) for s in samples)
    T = np.shape(samples[0]["oracle_futures"])[1]
    futures = torch.zeros((len(samples), J, T, 2), dtype=torch.float32)
    weights = torch.zeros((len(samples), J), dtype=torch.float32)
    for i, s in enumerate(samples):
        n = len(s["oracle_weights"])
        futures[i, :n] = torch.from_numpy(np.asarray(s["oracle_futures"], dtype=np.float32))
        weights[i, :n] = torch.from_numpy(np.asarray(s["oracle_weights"], dtype=np.float32))
    return {"oracle_futures": futures, "oracle_weights": weights}


def collate_drivable(samples: list[dict[str, Any]]) -> dict[str, torch.Tensor]:
    """The samples' distance fields (stacked), kink cell index maps and segments, padded (see `schema`).

    The samples' kink arrays must fit their own field and segment table (`schema.check_drivable_arrays`):
    `decode_sample` checks that for shard data, and `scgan_zoo.render.distance_field.drivable_field` builds
    them so; they are not checked again here.
    """
    B = len(samples)
    batch = {"drivable_dist": torch.from_numpy(np.stack([s["drivable_dist"] for s in samples]))}
    Hd, Wd = batch["drivable_dist"].shape[1:]
    cells = [np.asarray(s["drivable_kink_cells"]) for s in samples]
    cand = [np.asarray(s["drivable_kink_segments"]) for s in samples]
    segs = [np.asarray(s["drivable_segments"]) for s in samples]
    n = max(1, max(len(c) for c in cells))
    width = max([k.shape[1] for k in cand if len(k)], default=1)
    index_dtype = torch.int16 if n < torch.iinfo(torch.int16).max else torch.int32  # a smaller gather
    index = torch.zeros((B, Hd * Wd), dtype=index_dtype)
    out_cand = torch.zeros((B, n + 1, width), dtype=torch.int32)  # row 0: unused (index 0 = no kink cell)
    out_segs = torch.zeros((B, max(1, max(len(g) for g in segs)), len(SEGMENT_COLUMNS)), dtype=torch.float32)
    for i, (c, k, g) in enumerate(zip(cells, cand, segs, strict=True)):
        index[i, torch.from_numpy(c.astype(np.int64))] = torch.arange(1, len(c) + 1, dtype=index_dtype)
        if len(k):
            out_cand[i, 1 : len(k) + 1, : k.shape[1]] = torch.from_numpy(k.astype(np.int32))
        out_segs[i, : len(g)] = torch.from_numpy(g.astype(np.float32))
    batch["drivable_kink_index"] = index.view(B, Hd, Wd)
    batch["drivable_kink_segments"] = out_cand
    batch["drivable_segments"] = out_segs
    return batch


class ShardStream(IterableDataset):
    """Batches from a list of shard URLs for one DDP rank (see the module docstring for the rules).

    Args:
        urls: shard URLs/paths. counts: samples per shard (for the epoch length), or None.
        batch_size: samples per batch. train: training mode (shuffled, fixed-length, cycling).
        rank, world_size: this process's DDP position. epoch_batches: batches per rank and epoch
            (training; default from ``counts``). shuffle_buffer: samples in the shuffle buffer.
        seed: base seed. strict: raise on bad samples instead of skipping them.
        sample_filter: ``raw sample -> keep?`` (`scgan_zoo.data.filters.SampleFilter`), applied as samples are
            read, before shuffling and the resumption skip; the epoch length still counts every sample.
        batch_by: ``"sample"`` (default) or ``"window"`` (training batches of ``batch_size`` whole windows; see
            the module docstring). window_counts: windows per shard (the epoch length with ``"window"``).
    """

    def __init__(
        self,
        urls: list[str],
        batch_size: int,
        train: bool,
        counts: list[int] | None = None,
        rank: int = 0,
        world_size: int = 1,
        epoch_batches: int | None = None,
        shuffle_buffer: int = 1000,
        seed: int = 0,
        strict: bool = False,
        num_workers: int = 0,
        keys: tuple[str, ...] = KEYS,
        in_memory: bool = False,
        layout: SampleShapes | None = None,
        name: str = "?",
        sample_filter: Callable[[dict[str, Any]], bool] | None = None,
        batch_by: str = "sample",
        window_counts: list[int] | None = None,
    ) -> None:
        if not urls:
            raise ValueError("ShardStream: no shard URLs given")
        if batch_by not in ("sample", "window"):
            raise ValueError(f"ShardStream: batch_by must be 'sample' or 'window', got {batch_by!r}")
        self.batch_by = batch_by if train else "sample"  # evaluation batches stay per sample
        if batch_size < 1:
            raise ValueError(f"ShardStream: batch_size must be >= 1, got {batch_size}")
        self.urls, self.counts = list(urls), counts
        self.batch_size, self.train = batch_size, train
        self.rank, self.world_size = rank, world_size
        self.shuffle_buffer, self.seed, self.strict = shuffle_buffer, seed, strict
        if train and epoch_batches is None and self.batch_by == "window":
            if window_counts is None:
                raise ValueError("ShardStream: window batches need the shards' window counts (`count_windows`) "
                                 "or epoch_batches")
            epoch_batches = max(1, sum(window_counts) // (world_size * batch_size))
        if train and epoch_batches is None:
            if counts is None:
                raise ValueError("ShardStream: training needs shard sample counts (a manifest) or epoch_batches")
            epoch_batches = max(1, sum(counts) // (world_size * batch_size))
        self.epoch_batches = epoch_batches
        self.num_workers = num_workers  # only used to compute the evaluation length
        self.epoch, self.skip_batches = 0, 0
        self._read_failed, self._current_url = False, "?"
        self.keys = tuple(keys)
        self.in_memory = in_memory
        self.layout = layout
        self.name = name
        self.sample_filter = sample_filter
        # Shared with the DataLoader's workers (inherited when they start): corrupt samples, samples lost
        # with damaged shards, damaged shards. The main process reports them when a pass ends.
        self.counts_shared = multiprocessing.get_context().Array("q", 3, lock=True)
        self._raw_cache: dict[int, list[dict[str, Any]]] = {}
        self._decoded_cache: dict[tuple[str, str], dict[str, Any] | None] = {}
        self._damage: dict[int, tuple[int, int | None]] = {}  # shard -> (samples read, samples lost or None)
        self._reported_shards: set[int] = set()
        self._reported_samples: set[tuple[str, str]] = set()

    def __len__(self) -> int:
        if self.train:
            return self.epoch_batches
        if self.counts is None:
            raise TypeError("evaluation length unknown without shard counts")
        nw = max(1, self.num_workers)
        slots = self.world_size * nw
        total = 0
        for wid in range(nw):
            slot = self.rank * nw + wid
            if len(self.counts) >= slots:
                n = sum(self.counts[slot::slots])
            else:
                n = len(range(slot, sum(self.counts), slots))
            total += math.ceil(n / self.batch_size)
        return total

    # ------------------------------------------------------------------ slots
    def _slot(self) -> tuple[int, int, int, int]:
        """(slot, num_slots, virtual worker, num workers) of the calling worker process.

        The DataLoader takes batch ``i`` from worker ``i % nw``. After resuming at batch ``k`` the
        first batch comes from worker 0, so worker ``w`` plays the role of worker ``(w + k) % nw``
        of the interrupted run: the stream continues exactly.
        """
        info = get_worker_info()
        wid, nw = (info.id, info.num_workers) if info is not None else (0, 1)
        if self.train:
            wid = (wid + self.skip_batches) % nw
        return self.rank * nw + wid, self.world_size * nw, wid, nw

    def _raw_samples(self, slot: int, slots: int, rng: random.Random, cycle: bool) -> Iterator[dict[str, Any]]:
        order = list(range(len(self.urls)))
        if self.train:
            random.Random(f"{self.seed}-{self.epoch}").shuffle(order)  # same permutation on every rank
        by_shard = len(order) >= slots
        mine = order[slot::slots] if by_shard else order
        for pass_index in itertools.count():
            if self.train and by_shard:
                rng.shuffle(mine)
            elif self.train:  # by sample: every slot must walk the shards in the same order
                random.Random(f"{self.seed}-{self.epoch}-pass{pass_index}").shuffle(mine)
            index = yielded = 0
            # A damaged shard is counted by one slot only (in by-sample mode every slot reads every shard).
            shards = (self._shard_units(i, by_shard or i % slots == slot) for i in mine)
            keep = self.sample_filter
            for sample in itertools.chain.from_iterable(shards):
                if by_shard or index % slots == slot:
                    yielded += 1
                    yield sample
                index += 1
            if not cycle:
                return
            if yielded == 0:
                why = "" if keep is None else f" that the filter keeps ({getattr(keep, 'describe', lambda: keep)()})"
                raise RuntimeError(f"no readable samples{why} in shards {[self.urls[i] for i in mine]}")

    def use_context(self, context: Any) -> None:
        """Create the shared skip counts in ``context`` (a start method name or a multiprocessing context), the
        one the DataLoader starts its workers with."""
        if isinstance(context, str):
            context = multiprocessing.get_context(context)
        self.counts_shared = context.Array("q", 3, lock=True)

    def _count(self, corrupt: int = 0, lost: int = 0, shards: int = 0) -> None:
        with self.counts_shared.get_lock():
            for j, v in enumerate((corrupt, lost, shards)):
                self.counts_shared[j] += v

    def skip_counts(self) -> dict[str, int]:
        """Bad data seen by every worker since the last `reset_skip_counts`."""
        corrupt, lost, shards = self.counts_shared[:]
        return {"corrupt_samples": corrupt, "samples_in_damaged_shards": lost, "damaged_shards": shards}

    def reset_skip_counts(self) -> None:
        """Start a pass: zero the shared counts (main process; each worker starts with a fresh copy)."""
        with self.counts_shared.get_lock():
            self.counts_shared[:] = [0, 0, 0]
        self._reported_shards, self._reported_samples = set(), set()

    def _read(self, i: int, count: bool) -> Iterator[dict[str, Any]]:
        """The raw samples of shard ``i`` from its URL; a shard that ends before its manifest count, or with a
        read error, is damaged: its lost samples are remembered (`_damage`) and, with ``count``, reported."""
        self._read_failed, self._current_url = False, self.urls[i]
        n = 0
        keep = self.sample_filter  # here, so that the in-memory cache holds only the kept samples
        for s in samples_of(self.urls[i], self._handle_read_error):
            n += 1
            if keep is None or keep(s):
                yield s
        expected = self.counts[i] if self.counts is not None else None
        if self._read_failed or (expected is not None and n < expected):
            self._damage[i] = (n, max(0, expected - n) if expected is not None else None)
        if count:
            self._report_damage(i)

    def _report_damage(self, i: int) -> None:
        """Count shard ``i``'s losses, once per pass of the loader (`reset_skip_counts` starts a pass)."""
        if i not in self._damage or i in self._reported_shards:
            return
        self._reported_shards.add(i)
        n, lost = self._damage[i]
        self._count(lost=lost or 0, shards=1)
        expected = "?" if lost is None else n + lost
        log.warning("shard %s: %s of %s samples readable (%s lost)", self.urls[i], n, expected, "?" if lost is None else lost)

    def _shard_units(self, i: int, count: bool) -> Iterator[Any]:
        """Shard ``i``'s raw samples, or with window batches its windows (lists of raw samples)."""
        raws = self._shard_samples(i, count)
        return group_windows(raws) if self.batch_by == "window" else raws

    def _shard_samples(self, i: int, count: bool) -> Iterator[dict[str, Any]]:
        """The raw samples of shard ``i`` (read once and kept with ``in_memory``); ``count``: this slot reports
        the shard's damage."""
        if not self.in_memory:
            return self._read(i, count)
        if i not in self._raw_cache:
            kept = [*self.keys, *ORACLE_KEYS, "__key__", "__url__"]
            self._raw_cache[i] = [{k: s[k] for k in kept if k in s} for s in self._read(i, count=False)]
        if count:
            self._report_damage(i)
        return iter(self._raw_cache[i])

    def _handle_read_error(self, exn: Exception) -> bool:
        # webdataset appends the URL and the open stream to the exception's args: name the shard once.
        args = getattr(exn, "args", ()) or (type(exn).__name__,)
        text = f"{self._current_url}: {args[0] if isinstance(args[0], str) else type(exn).__name__}"
        if self.strict:
            raise ValueError(f"unreadable shard data (strict=True): {text}") from None
        self._read_failed = True
        log.warning("skipping the rest of an unreadable shard: %s", text)
        return True

    def _shuffled(self, samples: Iterator[dict[str, Any]], rng: random.Random) -> Iterator[dict[str, Any]]:
        buf: list[dict[str, Any]] = []
        for s in samples:
            if len(buf) < self.shuffle_buffer:
                buf.append(s)
                continue
            j = rng.randrange(len(buf))
            buf[j], s = s, buf[j]
            yield s
        rng.shuffle(buf)
        yield from buf

    def _decoded(self, raw: Iterator[dict[str, Any]]) -> Iterator[dict[str, Any]]:
        for r in raw:
            cache_key = (str(r.get("__url__")), str(r.get("__key__")))
            if cache_key in self._decoded_cache:
                sample = self._decoded_cache[cache_key]
                if sample is None:  # corrupt, logged when it was first decoded
                    self._skip_corrupt(cache_key, None)
                    continue
                yield sample
                continue
            try:
                sample = decode_sample(r, self.keys, self.layout)
            except ValueError as e:
                if self.strict:
                    raise ValueError(f"corrupt sample (strict=True): {e}") from None
                self._skip_corrupt(cache_key, e)
                sample = None
            if self.in_memory:
                self._decoded_cache[cache_key] = sample
                for k in [k for k in r if not k.startswith("__")]:  # the decoded arrays replace the bytes
                    del r[k]
            if sample is not None:
                yield sample

    def _skip_corrupt(self, key: tuple[str, str], error: Exception | None) -> None:
        """Count a corrupt sample once per pass of the loader (log it when first found)."""
        if error is not None:
            log.warning("skipping corrupt sample: %s", error)
        if key not in self._reported_samples:
            self._reported_samples.add(key)
            self._count(corrupt=1)

    def __iter__(self) -> Iterator[Batch]:
        self._reported_shards, self._reported_samples = set(), set()  # this worker's pass
        slot, slots, wid, nw = self._slot()
        rng = random.Random(f"{self.seed}-{self.epoch}-{slot}")
        raw = self._raw_samples(slot, slots, rng, cycle=self.train)
        if self.train:
            raw = self._shuffled(raw, rng)
            # Batches of this rank are drawn round-robin from its workers (worker i%nw gives batch i).
            n_mine = len(range(wid, self.epoch_batches, nw))
            skip = len(range(wid, self.skip_batches, nw))
            for _ in range(skip * self.batch_size):
                next(raw, None)
            n_out = n_mine - skip
        else:
            n_out = None
        if self.batch_by == "window":
            yield from self._window_batches(raw, n_out)
            return
        buf: list[dict[str, Any]] = []
        emitted = 0
        for s in self._decoded(raw):
            buf.append(s)
            if len(buf) == self.batch_size:
                yield collate(buf)
                buf, emitted = [], emitted + 1
                if n_out is not None and emitted >= n_out:
                    return
        if buf and not self.train:
            yield collate(buf)

    def _window_batches(self, windows: Iterator[list[dict[str, Any]]], n_out: int) -> Iterator[Batch]:
        """``n_out`` training batches of ``batch_size`` whole windows each (a window with a corrupt sample keeps
        its other samples)."""
        buf: list[dict[str, Any]] = []
        taken = emitted = 0
        for window in windows:
            buf.extend(self._decoded(iter(window)))
            taken += 1
            if taken == self.batch_size:
                if buf:
                    yield collate(buf)
                    emitted += 1
                buf, taken = [], 0
                if emitted >= n_out:
                    return


class ResumableLoader(DataLoader):
    """A DataLoader over a `ShardStream` that Lightning can checkpoint (epoch + batches consumed).

    Every ``iter()`` starts the next epoch (so partial epochs, e.g. with ``limit_train_batches``, never
    replay the same data), except the first one after `load_state_dict`, which continues the saved
    epoch after its consumed batches.
    """

    def __init__(self, dataset: ShardStream, **kwargs: Any) -> None:
        # Its own generator: creating an iterator then never draws on the global torch RNG, so the
        # random numbers of training (noise, penalty epsilons) do not depend on epoch boundaries.
        kwargs.setdefault("generator", torch.Generator().manual_seed(dataset.seed))
        kwargs.setdefault("worker_init_fn", worker_initializer())  # workers die with the main process, leave Ctrl-C to it
        if kwargs.get("multiprocessing_context") is not None:  # the shared skip counts must come from the workers' context
            dataset.use_context(kwargs["multiprocessing_context"])
        super().__init__(dataset, batch_size=None, persistent_workers=False, **kwargs)
        self._next_epoch = 0
        self._resume: tuple[int, int] | None = None
        self._consumed = 0
        self._exhausted = False

    def __iter__(self) -> Iterator[Any]:
        ds: ShardStream = self.dataset
        if self._resume is not None:
            (ds.epoch, ds.skip_batches), self._resume = self._resume, None
        else:
            ds.epoch, ds.skip_batches = self._next_epoch, 0
        self._next_epoch = ds.epoch + 1
        self._consumed, self._exhausted = ds.skip_batches, False
        ds.reset_skip_counts()
        for batch in super().__iter__():
            self._consumed += 1
            yield batch
        self._exhausted = True
        self.report_skips()

    def report_skips(self) -> dict[str, int]:
        """Log (once, for the whole pass and all workers) the bad data this pass skipped; returns the counts."""
        counts = self.dataset.skip_counts()
        if any(counts.values()):
            log.warning(
                "split %r: skipped %d corrupt samples and %d samples of %d damaged shards in this pass "
                "(see the warnings above for which; strict=True stops at the first)",
                self.dataset.name, counts["corrupt_samples"], counts["samples_in_damaged_shards"], counts["damaged_shards"],
            )
        return counts

    def state_dict(self) -> dict[str, int]:
        if self._resume is not None:  # loaded but not iterated yet
            return {"epoch": self._resume[0], "batches_consumed": self._resume[1]}
        if self._exhausted or (self.dataset.train and self._consumed >= len(self.dataset)):
            return {"epoch": self._next_epoch, "batches_consumed": 0}
        return {"epoch": self.dataset.epoch, "batches_consumed": self._consumed}

    def load_state_dict(self, state: dict[str, int]) -> None:
        self._resume = (int(state["epoch"]), int(state["batches_consumed"]))
