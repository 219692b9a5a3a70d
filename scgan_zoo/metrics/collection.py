"""The paper's table columns as one `MetricCollection` fed with ``(preds, batch)``.

Each column is a `BatchMetric`: a thin wrapper that takes the first ``num_samples`` samples of
``preds`` [B, K, T, 2], reads the rest of the inputs from the `scgan_zoo.batch.Batch` (via the wrapped
metric's ``batch_inputs``) and forwards ``update``/``forward``/``compute``/``reset`` to the
wrapped metric, which owns the states (so DDP syncing is the wrapped metric's own)::

    metrics = paper_metrics()            # or paper_metrics().clone(prefix="val/")
    metrics.update(preds, batch)         # preds [B, K >= 20, T, 2]
    metrics.compute()                    # {"l2_mean3_avg": ..., ..., "l2_min20_final": ...}

`oracle_metrics()` holds the columns against the distribution oracle, for data that has it (the synthetic
world's val/test samples); fed the same way, alone or added: ``paper_metrics().add_metrics(oracle_metrics())``.
"""

from __future__ import annotations

from typing import Any

from torch import Tensor
from torchmetrics import Metric, MetricCollection
from torchmetrics.wrappers.abstract import WrapperMetric

from scgan_zoo.batch import Batch
from scgan_zoo.metrics.displacement import DisplacementError, SampleSpread
from scgan_zoo.metrics.functional import FieldLookup, Path
from scgan_zoo.metrics.functional.oracle import MATCH_THRESHOLD
from scgan_zoo.metrics.offroad import OffRoadDistance, OffRoadFalsePositive
from scgan_zoo.metrics.oracle import OracleCoverage, OracleDisplacementError, OraclePrecision


class BatchMetric(WrapperMetric):
    """Feed a metric with ``(preds, batch)``, using only the first ``num_samples`` samples.

    Args:
        metric: a metric with ``batch_inputs(batch) -> (args, kwargs)`` (the classes of
            `scgan_zoo.metrics` have it); ``update(preds, *args, **kwargs)`` is what gets called.
        num_samples: how many of the K samples to use (the first ones); None = all. ``preds`` with
            fewer samples raise a ValueError.

    A metric whose ``reads_preds`` is False (`OracleDisplacementError`: a property of the data) gets only
    the batch's inputs, ``update(*args, **kwargs)``, and takes no ``num_samples``.
    """

    def __init__(self, metric: Metric, num_samples: int | None = None, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        if not isinstance(metric, Metric) or not callable(getattr(metric, "batch_inputs", None)):
            raise TypeError(f"BatchMetric needs a Metric with a batch_inputs(batch) method, got {type(metric).__name__}")
        if num_samples is not None and num_samples < 1:
            raise ValueError(f"num_samples must be >= 1 or None, got {num_samples}")
        self.reads_preds = bool(getattr(metric, "reads_preds", True))
        if not self.reads_preds and num_samples is not None:
            raise ValueError(f"{type(metric).__name__} reads no samples: num_samples must be None, got {num_samples}")
        self.metric = metric
        self.num_samples = num_samples

    def _inputs(self, preds: Tensor, batch: Batch) -> tuple[tuple[Any, ...], dict[str, Any]]:
        if not isinstance(preds, Tensor) or preds.ndim != 4:
            shape = tuple(preds.shape) if isinstance(preds, Tensor) else type(preds).__name__
            raise ValueError(f"preds must be a tensor [B, K, T, 2], got {shape}")
        if not isinstance(batch, Batch):
            raise TypeError(f"batch must be a scgan_zoo.batch.Batch, got {type(batch).__name__}")
        if self.num_samples is not None:
            if preds.shape[1] < self.num_samples:
                raise ValueError(
                    f"{type(self.metric).__name__} over {self.num_samples} samples needs preds with K >= "
                    f"{self.num_samples} samples per actor, got preds {tuple(preds.shape)}"
                )
            preds = preds[:, : self.num_samples]
        args, kwargs = self.metric.batch_inputs(batch)
        return ((preds, *args) if self.reads_preds else args), kwargs

    def update(self, preds: Tensor, batch: Batch) -> None:
        args, kwargs = self._inputs(preds, batch)
        self.metric.update(*args, **kwargs)
        self._update_count += 1

    def forward(self, preds: Tensor, batch: Batch) -> Any:
        args, kwargs = self._inputs(preds, batch)
        self._forward_cache = self.metric(*args, **kwargs)  # read by Lightning's step logging
        self._update_count += 1
        return self._forward_cache

    def compute(self) -> Any:
        return self.metric.compute()

    def sum_count(self) -> tuple[Tensor, Tensor]:
        """The wrapped metric's ``sum_count()`` (``compute() == sum / count``); AttributeError without one."""
        if not callable(getattr(self.metric, "sum_count", None)):
            raise AttributeError(f"{type(self.metric).__name__} keeps no (sum, count) states (no sum_count method)")
        return self.metric.sum_count()

    def reset(self) -> None:
        self.metric.reset()
        super().reset()


def paper_metrics(
    path: Path = "fast", tolerance: float = 0.0, lookup: FieldLookup | None = None
) -> MetricCollection:
    """The columns of the SC-GAN paper's tables, fed with ``update(preds [B, K >= 20, T, 2], batch)``.

    ``l2_*`` are displacement errors (``avg`` = ADE, ``final`` = FDE at 4 s), ``ord_*`` the
    off-road distance (m) and ``orfp_*`` the off-road false positives (%). ``mean3``/``min3`` use
    the first 3 samples, ``min20`` the first 20. ``spread20_final`` is the diversity of the 20
    samples (`SampleSpread`: mean distance of the 4 s points to their mean, metres; not a paper
    column). ``path``/``tolerance``/``lookup`` go to the off-road metrics.
    Compute groups are disabled: distinct columns may hold equal states after a batch (e.g. all
    zero off-road distances) and must still be updated separately.
    """
    columns: dict[str, BatchMetric] = {}
    for point in ("avg", "final"):
        columns[f"l2_mean3_{point}"] = BatchMetric(DisplacementError(point, "mean"), 3)
        columns[f"ord_mean3_{point}"] = BatchMetric(OffRoadDistance(point, path, lookup), 3)
        columns[f"orfp_mean3_{point}"] = BatchMetric(OffRoadFalsePositive(point, path, tolerance, lookup), 3)
        for k in (3, 20):
            columns[f"l2_min{k}_{point}"] = BatchMetric(DisplacementError(point, "min"), k)
    columns["spread20_final"] = BatchMetric(SampleSpread(), 20)
    return MetricCollection(columns, compute_groups=False)


def oracle_metrics(threshold: float = MATCH_THRESHOLD) -> MetricCollection:
    """The columns against the distribution oracle, fed like `paper_metrics` with ``update(preds [B, K >= 20,
    T, 2], batch)``; every batch must carry ``Batch.oracle_futures`` and ``oracle_weights`` (an error names the
    metric and the field otherwise), so add it only for data that has them.

    ``oracle_coverage20`` / ``oracle_precision20``: `OracleCoverage` / `OraclePrecision` of the first 20
    samples, matching within ``threshold`` m at every point; ``oracle_mean3_{avg,final}`` and
    ``oracle_min20_{avg,final}``: `OracleDisplacementError`, what a perfect sampler of the oracle gets in the
    columns ``l2_mean3_*`` and ``l2_min20_*``.
    """
    columns: dict[str, BatchMetric] = {
        "oracle_coverage20": BatchMetric(OracleCoverage(threshold), 20),
        "oracle_precision20": BatchMetric(OraclePrecision(threshold), 20),
    }
    for point in ("avg", "final"):
        columns[f"oracle_mean3_{point}"] = BatchMetric(OracleDisplacementError(point, "mean", 3))
        columns[f"oracle_min20_{point}"] = BatchMetric(OracleDisplacementError(point, "min", 20))
    return MetricCollection(columns, compute_groups=False)
