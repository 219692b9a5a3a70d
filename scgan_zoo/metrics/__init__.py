"""Trajectory metrics of the SC-GAN paper as torchmetrics metrics (DDP-safe sum/count states).

* `DisplacementError`: ADE / FDE, mean@K or min@K; `SampleSpread`: the samples' diversity;
  `WindowMinDisplacementError`: best of K per window, the Social-GAN (ETH/UCY) convention; `ZSensitivity`:
  the generator's sensitivity to its noise (pairwise sample distance / pairwise noise distance).
* `OffRoadDistance` (ORD, m) and `OffRoadFalsePositive` (ORFP, %): against the drivable region,
  exact (shapely) or fast (distance-field lookup, default).
* `paper_metrics()`: the paper's table columns as one `MetricCollection` fed ``(preds, batch)``.
* `ForecastingMetrics` / `leaderboard_metrics()`: minADE_K, minFDE_K, miss rate and brier-minFDE_K over
  K weighted modes (the Argoverse 2 leaderboard's convention; `scgan_zoo.metrics.functional.modes` makes the modes;
  `LeaderboardFromSamples` does both from samples).
* `OracleCoverage`, `OraclePrecision`, `OracleDisplacementError` / `oracle_metrics()`: against the
  distribution oracle (the futures the world could have produced, `Batch.oracle_futures`).
* `InterpretMetrics` / `InterpretFromSamples`: the INTERPRET challenge's (INTERACTION) minADE_K, minFDE_K and its
  miss rate (lateral 1 m, a speed-dependent longitudinal threshold in the ground truth's heading frame).
* `ByManoeuvre`: any of these per manoeuvre class of the ground truth (straight, left turn, U-turn, ...).
* `ByScene`: the summable states of any of these per scene (``meta["scene_id"]``), to recompute a column on any
  set of scenes (`scgan_zoo.metrics.scenes.pooled_value`; bootstrap intervals over scenes:
  `scgan_zoo.metrics.functional.bootstrap`).

The math lives in `scgan_zoo.metrics.functional`.
"""

from scgan_zoo.metrics.collection import BatchMetric, oracle_metrics, paper_metrics
from scgan_zoo.metrics.displacement import (
    DisplacementError,
    SampleSpread,
    WindowMinDisplacementError,
    ZSensitivity,
    sample_spread,
)
from scgan_zoo.metrics.forecasting import (
    ForecastingMetrics,
    LeaderboardFromSamples,
    leaderboard_metrics,
    leaderboard_names,
)
from scgan_zoo.metrics.functional import BoundaryRefinement, FieldLookup, pairwise_sample_distances, z_sensitivity
from scgan_zoo.metrics.interpret import InterpretFromSamples, InterpretMetrics
from scgan_zoo.metrics.manoeuvres import ByManoeuvre
from scgan_zoo.metrics.offroad import OffRoadDistance, OffRoadFalsePositive
from scgan_zoo.metrics.oracle import OracleCoverage, OracleDisplacementError, OraclePrecision
from scgan_zoo.metrics.scenes import ByScene, pooled_value

__all__ = [
    "BatchMetric",
    "ByManoeuvre",
    "ByScene",
    "DisplacementError",
    "BoundaryRefinement",
    "FieldLookup",
    "ForecastingMetrics",
    "InterpretFromSamples",
    "InterpretMetrics",
    "LeaderboardFromSamples",
    "OffRoadDistance",
    "OffRoadFalsePositive",
    "OracleCoverage",
    "OracleDisplacementError",
    "OraclePrecision",
    "SampleSpread",
    "WindowMinDisplacementError",
    "ZSensitivity",
    "leaderboard_metrics",
    "leaderboard_names",
    "oracle_metrics",
    "paper_metrics",
    "pairwise_sample_distances",
    "pooled_value",
    "sample_spread",
    "z_sensitivity",
]
