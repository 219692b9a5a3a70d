"""Per-actor drivable region (after Niedoba et al., as used by SC-GAN).

Region rule
-----------
For a target actor at world position ``xy`` with heading ``h`` and speed ``v``:

1. **Start lanes.** The lane segments (of the types in ``lane_types``, default vehicle and bus lanes)
   whose polygon (`LaneSegment.polygon`) contains ``xy`` *and* whose direction at the nearest
   centerline point is within ``heading_tolerance`` (default 45 deg) of ``h``. All such lanes are
   used (overlapping intersection lanes). Status ``"lane_graph"``.
   If there is none, the nearest aligned lane whose polygon is within ``max_lane_distance``
   (default 3 m) is used. Status ``"nearest_lane"``.
2. **Walk.** From the start lanes the directed lane graph is walked through successors and
   left/right neighbours (lane changes are on-road), best-first by path length. A neighbour is
   entered only if it drives the same way: its direction at the projection of the current lane's
   centerline midpoint (by arc length) must be within ``heading_tolerance`` of the current lane's
   direction there. Argoverse 2 neighbour ids often name the oncoming lane across the centre line
   (on the shared sample about a third of the links); following those would add the oncoming
   carriageway and, through its successors, the road behind the actor. (The synthetic world
   only links same-direction neighbours, so the check never rejects one there.) The check is
   made once per map, per link.
   Path length is measured along centerlines from the actor's projection onto its start lane: a
   lane starting ``d0`` metres ahead is entered if ``d0 < reach``; a successor starts at
   ``d0 + length(lane)``; a neighbour runs alongside, so it keeps the same ``d0``. Lanes are taken
   whole. Ids pointing at lanes absent from the map (or of other types) are ignored; a dead end
   simply ends the walk. ``reach`` covers where the actor can get within ``horizon`` seconds::

       reach = max(v * horizon + 0.5 * max_accel * horizon**2, min_length) + margin
             = max(4 v + 16, 20) + 5 m with the defaults (horizon 4 s, max_accel 2 m/s^2).

3. **Region** = the union of the visited lane polygons (invalid ones repaired once per map with
   `shapely.make_valid`, keeping the polygonal parts). It is not clipped to any raster. (If the
   visited lanes only have degenerate outlines, the union is empty and step 4 applies.)
4. **Fallbacks.** With no start lane (e.g. a parking lot), the region is the union of the map's
   drivable-area polygons clipped to the disc of radius ``reach`` around the actor; status
   ``"drivable_area"``. If that is empty too, or the map has nothing, the region is empty;
   status ``"empty"``.

The region's signed distance field lives in `scgan_zoo.render.distance_field`.
"""

from __future__ import annotations

import heapq
import math

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry

from scgan_zoo.geometry import world_to_actor, wrap_angle
from scgan_zoo.scene import Map

STATUSES = ("lane_graph", "nearest_lane", "drivable_area", "empty")
"""Possible ``drivable_status`` values, in order of preference (see the module docstring)."""

_EMPTY = shapely.Polygon()
_UNION_CACHE = 256  # lane-set unions kept per finder (per map)


def _polygonal(geom: BaseGeometry) -> BaseGeometry:
    """Repair ``geom`` and keep only its polygonal parts (empty polygon when none)."""
    if not geom.is_valid:
        geom = shapely.make_valid(geom)
    if geom.geom_type in ("Polygon", "MultiPolygon"):
        return geom
    parts = [p for p in shapely.get_parts(geom) if p.geom_type in ("Polygon", "MultiPolygon")]
    return shapely.union_all(parts) if parts else _EMPTY


def _ring_polygon(points: np.ndarray) -> BaseGeometry:
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 2 or len(points) < 3:
        return _EMPTY
    return _polygonal(shapely.Polygon(points))


class DrivableRegionFinder:
    """Per-map precomputation (lane polygons, STR-tree, centerline arc lengths) for fast region queries.

    Args:
        map: the scene's HD map (world frame).
        horizon: seconds the region must cover.
        max_accel: m/s^2 assumed for the reach length.
        min_length: lower bound on the reach before ``margin``, metres.
        margin: metres added to the reach.
        heading_tolerance: max |lane direction - actor heading| (rad) for a lane to be the actor's,
            and max |neighbour direction - lane direction| for the walk to enter a neighbour.
        max_lane_distance: metres within which the nearest aligned lane is used as a fallback.
        lane_types: lane types that can hold the actor (``LaneSegment.lane_type``).
    """

    def __init__(
        self,
        map: Map,
        horizon: float = 4.0,
        max_accel: float = 2.0,
        min_length: float = 20.0,
        margin: float = 5.0,
        heading_tolerance: float = math.pi / 4,
        max_lane_distance: float = 3.0,
        lane_types: tuple[str, ...] = ("VEHICLE", "BUS"),
    ) -> None:
        if horizon <= 0 or max_accel < 0 or min_length < 0 or margin < 0 or max_lane_distance < 0:
            raise ValueError(
                "DrivableRegionFinder: horizon must be > 0 and max_accel, min_length, margin, "
                "max_lane_distance >= 0"
            )
        if not 0 <= heading_tolerance <= math.pi:
            raise ValueError(
                f"DrivableRegionFinder: heading_tolerance must be in [0, pi], got {heading_tolerance}"
            )
        self.horizon = float(horizon)
        self.max_accel = float(max_accel)
        self.min_length = float(min_length)
        self.margin = float(margin)
        self.heading_tolerance = float(heading_tolerance)
        self.max_lane_distance = float(max_lane_distance)

        lanes = [lane for lane in map.lanes.values() if lane.lane_type in lane_types]
        self.lane_ids: list[int] = [lane.id for lane in lanes]
        self._index = {lane_id: i for i, lane_id in enumerate(self.lane_ids)}
        self._unions: dict[frozenset[int], BaseGeometry] = {}
        self._centerlines: list[np.ndarray] = []
        self._cum: list[np.ndarray] = []  # arc length at each centerline vertex
        self._successors: list[list[int]] = []
        polys = []
        for lane in lanes:
            cl = np.asarray(lane.centerline, dtype=np.float64).reshape(-1, 2)
            if len(cl) < 2:
                raise ValueError(f"Map: lane {lane.id} centerline needs >= 2 points, got {len(cl)}")
            self._centerlines.append(cl)
            self._cum.append(np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(cl, axis=0), axis=1))]))
            self._successors.append([self._index[s] for s in lane.successors if s in self._index])
            polys.append(_ring_polygon(lane.polygon()))
        self._neighbors: list[list[int]] = [
            [
                self._index[n]
                for n in (lane.left_neighbor, lane.right_neighbor)
                if n is not None and n in self._index and self._same_direction(i, self._index[n])
            ]
            for i, lane in enumerate(lanes)
        ]
        self.lane_polygons = np.array(polys, dtype=object)
        self._lane_tree = shapely.STRtree(self.lane_polygons)
        areas = [_ring_polygon(a) for a in map.drivable_areas]
        self.area_polygons = np.array([a for a in areas if not a.is_empty], dtype=object)
        self._area_tree = shapely.STRtree(self.area_polygons)

    # ------------------------------------------------------------------ pieces of the rule
    def reach(self, speed: float) -> float:
        """Path length (m) the region must cover for an actor at ``speed`` m/s (module docstring)."""
        T = self.horizon
        return max(max(float(speed), 0.0) * T + 0.5 * self.max_accel * T * T, self.min_length) + self.margin

    def _project(self, i: int, xy: np.ndarray) -> tuple[float, float, float]:
        """(distance, arc length, direction) of the nearest point on lane ``i``'s centerline."""
        cl = self._centerlines[i]
        a, d = cl[:-1], np.diff(cl, axis=0)
        L2 = np.einsum("ij,ij->i", d, d)
        t = np.clip(np.einsum("ij,ij->i", xy - a, d) / np.maximum(L2, 1e-12), 0.0, 1.0)
        dist = np.linalg.norm(a + t[:, None] * d - xy, axis=1)
        k = int(np.argmin(dist))
        s = self._cum[i][k] + t[k] * math.sqrt(L2[k])
        return float(dist[k]), float(s), math.atan2(d[k, 1], d[k, 0])

    def _aligned(self, direction: float, heading: float) -> bool:
        return abs(float(wrap_angle(direction - heading))) <= self.heading_tolerance

    def _same_direction(self, i: int, j: int) -> bool:
        """Whether lane ``j`` drives like lane ``i`` beside ``i``'s midpoint (the walk's neighbour rule)."""
        cl, cum = self._centerlines[i], self._cum[i]
        half = 0.5 * float(cum[-1])
        k = min(int(np.searchsorted(cum, half, side="right")) - 1, len(cl) - 2)
        seg = cl[k + 1] - cl[k]
        seg_len = float(np.hypot(*seg))
        t = (half - float(cum[k])) / seg_len if seg_len > 0 else 0.0
        _, _, direction_j = self._project(j, cl[k] + t * seg)
        return self._aligned(direction_j, math.atan2(seg[1], seg[0]))

    def start_lanes(self, xy_world: np.ndarray, heading_world: float) -> tuple[dict[int, float], str]:
        """Start lanes as ``{lane index: arc length of the actor's projection}`` and the status.

        Status is ``"lane_graph"`` (inside aligned lanes), ``"nearest_lane"`` (fallback) or ``"empty"``.
        """
        xy = np.asarray(xy_world, dtype=np.float64).reshape(2)
        point = shapely.Point(xy)
        starts: dict[int, float] = {}
        for i in self._lane_tree.query(point, predicate="intersects"):
            _, s, direction = self._project(int(i), xy)
            if self._aligned(direction, heading_world):
                starts[int(i)] = s
        if starts:
            return starts, "lane_graph"
        best: tuple[float, int, float] | None = None
        near = self._lane_tree.query(point, predicate="dwithin", distance=self.max_lane_distance)
        if len(near):
            dists = shapely.distance(self.lane_polygons[near], point)
            for i, dist in zip(near, dists, strict=True):
                _, s, direction = self._project(int(i), xy)
                if self._aligned(direction, heading_world) and (best is None or dist < best[0]):
                    best = (float(dist), int(i), s)
        if best is not None:
            return {best[1]: best[2]}, "nearest_lane"
        return {}, "empty"

    def reachable_lanes(
        self, xy_world: np.ndarray, heading_world: float, speed: float
    ) -> tuple[dict[int, float], str]:
        """Lanes of the region as ``{lane id: path length from the actor to the lane's start}``.

        The start lanes have a non-positive entry (the actor is already on them). Status as in
        `start_lanes`.
        """
        starts, status = self.start_lanes(xy_world, heading_world)
        reach = self.reach(speed)
        heap = [(-s, i) for i, s in starts.items()]
        heapq.heapify(heap)
        d0_of: dict[int, float] = {}
        while heap:
            d0, i = heapq.heappop(heap)
            if i in d0_of:
                continue
            d0_of[i] = d0
            d_next = d0 + float(self._cum[i][-1])
            if d_next < reach:
                for j in self._successors[i]:
                    if j not in d0_of:
                        heapq.heappush(heap, (d_next, j))
            for j in self._neighbors[i]:
                if j not in d0_of:
                    heapq.heappush(heap, (d0, j))
        return {self.lane_ids[i]: d for i, d in d0_of.items()}, status

    # ------------------------------------------------------------------ the region
    def _lane_union(self, lanes: frozenset[int]) -> BaseGeometry:
        """Union of the lanes' polygons (world frame), cached: an actor's successive samples (and
        actors following each other) often reach the same set of lanes."""
        region = self._unions.get(lanes)
        if region is None:
            if len(self._unions) >= _UNION_CACHE:
                self._unions.pop(next(iter(self._unions)))  # oldest first
            region = self._unions[lanes] = _polygonal(
                shapely.union_all(self.lane_polygons[[self._index[i] for i in sorted(lanes)]])
            )
        return region

    def region(self, xy_world: np.ndarray, heading_world: float, speed: float) -> tuple[BaseGeometry, str]:
        """The drivable region (shapely geometry, world frame) and its status (one of `STATUSES`)."""
        lanes, status = self.reachable_lanes(xy_world, heading_world, speed)
        if lanes:
            region = self._lane_union(frozenset(lanes))
            if not region.is_empty:  # else only degenerate lane outlines: use the fallback
                return region, status
        if len(self.area_polygons):
            xy = np.asarray(xy_world, dtype=np.float64).reshape(2)
            disc = shapely.Point(xy).buffer(self.reach(speed), quad_segs=16)
            hits = self._area_tree.query(disc, predicate="intersects")
            if len(hits):
                area = _polygonal(shapely.intersection(shapely.union_all(self.area_polygons[hits]), disc))
                if not area.is_empty:
                    return area, "drivable_area"
        return _EMPTY, "empty"


def to_actor_frame(geom: BaseGeometry, origin_world: np.ndarray, heading_world: float) -> BaseGeometry:
    """A world-frame geometry in the actor frame of an actor at ``origin_world`` [2] with ``heading_world``."""
    origin = np.asarray(origin_world, dtype=np.float64).reshape(2)
    return shapely.transform(geom, lambda pts: world_to_actor(pts, origin, heading_world))
