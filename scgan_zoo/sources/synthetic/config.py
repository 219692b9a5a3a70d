"""`SyntheticWorldConfig`, the knobs of the synthetic world, the names of the manoeuvres and the world version."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, fields
from typing import Any

LEFT, STRAIGHT, RIGHT, STATIONARY = "left", "straight", "right", "stationary"
MANEUVERS = (LEFT, STRAIGHT, RIGHT)  # what a lane can allow, ordered from the leftmost lane

WORLD_VERSION = 3
"""Bumped whenever the same seed and default config give another world (layout, traffic, simulation, noise or the
oracle's draws); recorded in the manifest of ``data synth``, so that a dataset of an older world is told apart
(`scgan_zoo.data.prepare` regenerates it). `WORLD_CHANGES` says what each version changed."""

MAX_ARM_ANGLE_JITTER = 22.5
"""Degrees: ``arm_angle_jitter`` stays below it, so arms 90 degrees apart stay over 45 apart, in their order."""
MAX_ARM_CURVATURE = 1.0 / 30.0
"""1/m: the sharpest bend ``arm_curvature`` allows (radius 30 m: the inner kerb of the widest road, 3 x 3.8 m,
and its sidewalk stay well clear of the bend's centre, so the lane boundaries never fold)."""
MAX_ARM_BEND = 60.0
"""Degrees: the most a bent arm turns; beyond it the road runs straight on (a bend, not a loop into its neighbour)."""

WORLD_CHANGES = {
    1: "the first recorded world version (datasets written before it record none)",
    2: "stop signs release the vehicles waiting at them (the wait counted only within 2 m of the stop position, "
       "where most cars, resting their minimum gap of 1.5-3 m short of it, never were)",
    3: "defaults chosen from the gap table against the Argoverse 2 sample (benchmarks/README.md, 'The synthetic "
       "world against real roads'): straight three times as likely as each turn, half the arms red for 2-9 s, "
       "lane changes, left turners yielding to oncoming traffic, a fifth of the arms bent and every arm within "
       "10 degrees of its nominal direction; the same config as version 2's gives version 2's world "
       "(`WORLD_V2_OPTIONS`)",
}

WORLD_V2_OPTIONS: dict[str, Any] = {
    "maneuver_weights": (1.0, 1.0, 1.0), "red_light_probability": 0.0, "lane_change_probability": 0.0,
    "yield_to_oncoming": False, "curved_arm_probability": 0.0, "arm_curvature": (0.005, 0.02),
    "arm_angle_jitter": 0.0,
}
"""The fields whose defaults world version 3 changed, at their version 2 values: ``SyntheticWorldConfig(
**WORLD_V2_OPTIONS)`` is version 2's default world, bit for bit (``configs/data/synthetic_world_v2.yaml`` sets them)."""


@dataclass(frozen=True)
class SyntheticWorldConfig:
    """Knobs of the synthetic world. ``(lo, hi)`` pairs are uniform ranges drawn per scene/actor.

    Counts are inclusive integer ranges; speeds in m/s, lengths in metres, noise as standard deviations.
    """

    num_steps: int = 110  # 11 s at 10 Hz, like Argoverse 2
    num_vehicles: tuple[int, int] = (10, 20)
    num_pedestrians: tuple[int, int] = (2, 8)
    num_cyclists: tuple[int, int] = (0, 3)
    bus_probability: float = 0.08
    t_intersection_probability: float = 0.35
    lanes_per_approach: tuple[int, int] = (1, 3)
    symmetric_road_probability: float = 0.7
    lane_width: tuple[float, float] = (3.2, 3.8)
    approach_length: tuple[float, float] = (45.0, 90.0)
    segment_length: tuple[float, float] = (15.0, 35.0)
    corner_margin: tuple[float, float] = (3.0, 6.0)
    crosswalk_probability: float = 0.8
    crosswalk_width: tuple[float, float] = (3.0, 4.5)
    stop_sign_probability: float = 0.2
    red_light_probability: float = 0.5  # per arm: a red light holds its approach until ``red_until`` (0: off)
    red_until: tuple[float, float] = (2.0, 9.0)  # scene time (s) when a red arm's light turns green
    speed_limit: tuple[float, float] = (10.0, 15.0)  # per scene
    desired_speed_factor: tuple[float, float] = (0.8, 1.05)  # per vehicle, times the speed limit
    lateral_accel: tuple[float, float] = (1.5, 3.0)  # per vehicle comfort limit on curves, m/s^2
    maneuver_weights: tuple[float, float, float] = (1.0, 4.0, 1.0)  # left, straight, right
    arrival_window: tuple[float, float] = (-2.0, 8.0)  # target time at the stop line, s
    position_noise: float = 0.07
    heading_noise: float = 0.01
    speed_noise: float = 0.1
    accel_noise: float = 0.2
    heading_rate_noise: float = 0.02
    pedestrian_position_noise: float = 0.1
    pedestrian_heading_noise: float = 0.1
    noise_correlation: float = 0.9  # AR(1) coefficient per 0.1 s step, in [0, 1)
    world_offset: float = 500.0  # intersection centre drawn in [-offset, offset]^2
    # Road geometry (`scgan_zoo.sources.synthetic.layout`; 0: off). Per arm: its direction drawn within
    # +-``arm_angle_jitter`` degrees of its nominal multiple of 90 (below `MAX_ARM_ANGLE_JITTER`: every arm stays
    # nearer its own nominal direction than its neighbours', and a straight nearer straight than a turn), the
    # arm's mouth moved out until the roads clear each other; with ``curved_arm_probability`` its road bends,
    # ``arm_bend_offset`` metres beyond the intersection box (past its crosswalk), at a constant curvature drawn
    # from ``arm_curvature`` (1/m, to the left or the right) for at most `MAX_ARM_BEND`, then runs straight on.
    arm_angle_jitter: float = 10.0
    curved_arm_probability: float = 0.2
    arm_curvature: tuple[float, float] = (0.003, 0.012)  # 1/m, |curvature| of a bend (radius 83-333 m)
    arm_bend_offset: tuple[float, float] = (8.0, 20.0)  # m from the box edge to where a bend starts
    # Lane changes (`scgan_zoo.sources.synthetic.traffic`; 0: off): per vehicle on a multi-lane approach, the
    # probability that it changes once into an adjacent same-direction lane before the intersection (taking a
    # manoeuvre that lane allows), its lateral move lasting ``lane_change_duration`` seconds at its desired speed.
    lane_change_probability: float = 0.3
    lane_change_duration: tuple[float, float] = (3.0, 6.0)  # (the approaches are 45-90 m long)
    # Left turners yield to oncoming straight / right-turning traffic (`scgan_zoo.sources.synthetic.simulation`;
    # False: off), accepting a gap of at least their ``critical_gap`` (s, drawn per vehicle).
    yield_to_oncoming: bool = True
    critical_gap: tuple[float, float] = (4.0, 5.5)

    def __post_init__(self) -> None:
        for f in fields(self):  # ranges given as JSON lists (``--world``, a manifest) are checked as the tuples are
            if isinstance(getattr(self, f.name), list):
                object.__setattr__(self, f.name, tuple(getattr(self, f.name)))
        if self.num_steps < 1:
            raise ValueError(f"SyntheticWorldConfig.num_steps must be >= 1, got {self.num_steps}")
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, tuple) and f.name != "maneuver_weights":
                # arrival_window may start below 0: vehicles already past the stop line at t=0.
                if len(value) != 2 or not value[0] <= value[1] or (value[0] < 0 and f.name != "arrival_window"):
                    raise ValueError(f"SyntheticWorldConfig.{f.name} must be (lo, hi) with 0 <= lo <= hi, got {value!r}")
            elif f.name.endswith("_probability") and not 0.0 <= value <= 1.0:
                raise ValueError(f"SyntheticWorldConfig.{f.name} must be in [0, 1], got {value!r}")
            elif f.name.endswith("_noise") and value < 0:
                raise ValueError(f"SyntheticWorldConfig.{f.name} must be >= 0, got {value!r}")
        if self.lanes_per_approach[0] < 1:
            raise ValueError(f"SyntheticWorldConfig.lanes_per_approach must start at >= 1, got {self.lanes_per_approach}")
        for name in ("lane_width", "approach_length", "segment_length", "speed_limit", "desired_speed_factor",
                     "lateral_accel"):
            if getattr(self, name)[0] <= 0:
                raise ValueError(f"SyntheticWorldConfig.{name} must be positive, got {getattr(self, name)}")
        w = self.maneuver_weights
        if len(w) != 3 or min(w) < 0 or max(w) <= 0:
            raise ValueError(f"SyntheticWorldConfig.maneuver_weights must be 3 weights >= 0, not all 0, got {w!r}")
        if not 0.0 <= self.arm_angle_jitter < MAX_ARM_ANGLE_JITTER:
            raise ValueError(f"SyntheticWorldConfig.arm_angle_jitter must be in [0, {MAX_ARM_ANGLE_JITTER}) degrees, "
                             f"got {self.arm_angle_jitter!r}")
        if self.arm_curvature[1] > MAX_ARM_CURVATURE:
            raise ValueError(f"SyntheticWorldConfig.arm_curvature must be at most {MAX_ARM_CURVATURE:.4f} 1/m "
                             f"(radius 30 m), got {self.arm_curvature!r}")
        crosswalk_end = 0.5 + self.crosswalk_width[1]  # crosswalks lie 0.5 m .. 0.5 m + width beyond the box
        if self.curved_arm_probability > 0 and self.arm_bend_offset[0] < crosswalk_end:
            raise ValueError(f"SyntheticWorldConfig.arm_bend_offset must start at >= {crosswalk_end} m (beyond the "
                             f"widest crosswalk, 0.5 m + crosswalk_width[1]), got {self.arm_bend_offset!r}")
        for name in ("lane_change_duration", "critical_gap"):
            if getattr(self, name)[0] <= 0:
                raise ValueError(f"SyntheticWorldConfig.{name} must be positive, got {getattr(self, name)}")
        if not isinstance(self.yield_to_oncoming, bool):
            raise ValueError(f"SyntheticWorldConfig.yield_to_oncoming must be True or False, got {self.yield_to_oncoming!r}")
        if not 0.0 <= self.noise_correlation < 1.0:
            raise ValueError(f"SyntheticWorldConfig.noise_correlation must be in [0, 1), got {self.noise_correlation}")

    def to_dict(self) -> dict[str, Any]:
        """Every field as JSON values (tuples as lists), as the manifest records the world config."""
        return json.loads(json.dumps(asdict(self)))
