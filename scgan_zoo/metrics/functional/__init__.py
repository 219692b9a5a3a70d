"""Functional trajectory metrics: the math behind `scgan_zoo.metrics` (torchmetrics style).

Modules: `displacement` (ADE/FDE), `regions` (decoding the drivable polygons, the exact distance),
`offroad` (the fast distance-field path, ORD and ORFP), `forecasting` (the leaderboards' metrics over
weighted modes), `modes` (`samples_to_modes`: a generator's samples as those weighted modes), `oracle` (against
the distribution oracle), `interpret` (the INTERPRET challenge's). One public function per metric:
`displacement_error`, `mean_offroad_distance`, `offroad_false_positive_rate`, `forecasting_metrics`
(minADE/minFDE/miss rate/brier-minFDE together), `oracle_coverage`, `oracle_precision`,
`oracle_displacement_error`, `interpret_metrics` (minADE/minFDE/the INTERPRET miss rate).

Each metric has an ``_update`` function that turns one batch into additive statistics
(``sum``, ``count``) and a ``_compute`` function that turns the accumulated statistics into the
value; the classes in `displacement` and `offroad` only keep those statistics as states with
``dist_reduce_fx="sum"``, so the distributed value equals the single-process one.

Shapes: ``B`` actors, ``K`` predicted samples per actor, ``T`` future points.

* ``preds``  [B, K, T, 2] predicted positions (actor frame, metres)
* ``target`` [B, T, 2] ground-truth positions
* ``valid``  [B, T] bool, whether the ground-truth point is observed (``None``: all observed)

Reductions (the same for every metric): a per-actor value is computed over the actor's valid
timesteps (``"avg"``) or its final point ``T - 1`` (``"final"``; actors whose final ground-truth
point is invalid are excluded), reduced over the K samples, then averaged over the actors that
have at least one evaluated point. ORFP is a pooled ratio over (actor, sample, timestep) pairs.

Off-road distances
------------------
The drivable region of each actor is a shapely polygon in its actor frame (WKB bytes, ``b""``
or an empty geometry for "no region"; actors with an empty region are excluded from the off-road
metrics). Two ways to get the distance from a point to the region (0 inside):

* ``"exact"``: `shapely.distance` to the polygon (vectorised, CPU, float64). The reference.
* ``"fast"``: bilinear interpolation of the region's signed distance field (metres, negative
  inside, on a `RasterGeometry`) with torch on the points' device, clamped at 0. Interpolating a
  distance field is exact where it is locally a unit-slope plane (near a straight boundary) but
  sags by up to ~0.4 of a cell on ridges and at polygon corners. In those *kink cells* (found when
  the dataset is built, `scgan_zoo.render.distance_field`) the points get the exact distance to the
  cell's candidate boundary segments instead (`BoundaryRefinement`, `segment_distance`), also in
  torch on the device; without that data a run-time kink test sends them to the exact path. Points
  outside the field's pixel-centre grid, lookups beyond ``FieldLookup.exact_beyond`` and non-finite
  lookups are recomputed exactly (shapely), point by point.
"""

from scgan_zoo.batch import BoundaryRefinement  # the fast path's kink data, as a batch carries it
from scgan_zoo.metrics.functional._common import OverSamples, Path, Point
from scgan_zoo.metrics.functional.displacement import displacement_error, displacement_errors
from scgan_zoo.metrics.functional.forecasting import forecasting_metrics, top_k_modes
from scgan_zoo.metrics.functional.interpret import interpret_metrics, longitudinal_threshold
from scgan_zoo.metrics.functional.modes import ModeMethod, joint_samples_to_modes, samples_to_modes
from scgan_zoo.metrics.functional.offroad import (
    FieldLookup,
    fast_offroad_distance,
    mean_offroad_distance,
    offroad_distance,
    offroad_false_positive_rate,
    segment_distance,
)
from scgan_zoo.metrics.functional.oracle import (
    expected_min,
    oracle_coverage,
    oracle_displacement_error,
    oracle_matches,
    oracle_precision,
)
from scgan_zoo.metrics.functional.regions import RegionInput, decode_regions, exact_offroad_distance

__all__ = [
    "BoundaryRefinement",
    "FieldLookup",
    "ModeMethod",
    "OverSamples",
    "Path",
    "Point",
    "RegionInput",
    "decode_regions",
    "displacement_error",
    "displacement_errors",
    "exact_offroad_distance",
    "expected_min",
    "fast_offroad_distance",
    "forecasting_metrics",
    "interpret_metrics",
    "longitudinal_threshold",
    "mean_offroad_distance",
    "offroad_distance",
    "offroad_false_positive_rate",
    "oracle_coverage",
    "oracle_displacement_error",
    "oracle_matches",
    "oracle_precision",
    "joint_samples_to_modes",
    "samples_to_modes",
    "segment_distance",
    "top_k_modes",
]
