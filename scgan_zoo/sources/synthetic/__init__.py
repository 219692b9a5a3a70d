"""Procedural synthetic driving world: one intersection, its lane graph and traffic, as a `Scene`.

What it generates
-----------------
Each seed gives one scene around one intersection, built in a local frame and then rotated by a
random angle and shifted by a random offset into the world frame. One module per concern, each with
the rules it implements in its docstring:

* `config`: `SyntheticWorldConfig` (the knobs), the manoeuvre names (``LEFT``, ``STRAIGHT``, ...) and
  ``WORLD_VERSION``, bumped whenever a seed's world changes (recorded in the dataset manifest).
* `layout`, the road: a 4-way or T intersection, its lane graph (Argoverse 2 semantics), turn-only
  lanes, drivable areas and crosswalks; as options, arms at angles off the multiples of 90 degrees
  (``arm_angle_jitter``) and roads that bend (``curved_arm_probability``, ``arm_curvature``, ``arm_bend_offset``).
* `traffic`, who drives where and how: vehicles, buses and cyclists with their manoeuvre, route,
  speed cap, driver parameters and arrival time, and (options) a lane change and a critical gap.
* `simulation`, how they move: an IDM car follower along each route (leaders on the own, diverging
  and merging lanes; stop signs and, as options, red lights, lane changes with gap acceptance, and left
  turners yielding to oncoming traffic; entering and leaving), and the true states it gives.
* `pedestrians`: the context pedestrians, on crosswalks and sidewalks.
* `world`, the scene: `generate_world` / `generate_scene` (world frame, Argoverse 2 track conventions,
  tracker noise) and `SyntheticWorld`, the ground truth it knows (lane manoeuvres, connector turns,
  lane paths, stop signs).
* `compliance`: `classify_maneuver` and `compliance_stats` (below).
* `oracle`: `SyntheticOracle`, the distribution oracle: for a sample (a vehicle at step t_c), the futures
  the world could have produced from the same past, by re-simulating the vehicle with its open choices
  drawn again (written into the val/test shards of ``data synth``).

Scene-compliance cases
----------------------
The case the paper studies is a vehicle whose past says "straight" while its lane forces a turn
(a left-only lane approached at near-constant speed, turning only within the next 4 s). To make it
frequent, each vehicle is given a target arrival time at its stop line drawn from
``arrival_window`` (seconds of scene time) and is placed (or made to enter) accordingly, so most
turning vehicles reach the intersection while a 0.4 s history and a 4 s future both fit in the
scene. `compliance_stats` measures it over eligible samples (vehicle moving at ``min_speed`` at
t, valid over t-4 .. t+40): "straight history" means a heading change of at most
``max_history_turn`` over the history, and the future manoeuvre comes from `classify_maneuver` on
the 8 future points t+5 .. t+40 in the actor frame. With the default config about 18-19% of
eligible samples are such cases (18.1% over seeds 0-19, 18.9% over seeds 0-199).

Speed: about 13 ms of CPU per default scene (~21 actors, 110 steps), dominated by the vectorised
car-follower loop.

Everything is drawn from ``np.random.default_rng(seed)``: the same seed gives bit-identical arrays.
"""

from scgan_zoo.sources.synthetic.compliance import classify_maneuver, compliance_stats
from scgan_zoo.sources.synthetic.config import (
    LEFT,
    MANEUVERS,
    RIGHT,
    STATIONARY,
    STRAIGHT,
    WORLD_CHANGES,
    WORLD_V2_OPTIONS,
    WORLD_VERSION,
    SyntheticWorldConfig,
)
from scgan_zoo.sources.synthetic.oracle import OracleConfig, OracleFutures, SyntheticOracle
from scgan_zoo.sources.synthetic.world import SyntheticWorld, generate_scene, generate_world

__all__ = [
    "LEFT",
    "MANEUVERS",
    "RIGHT",
    "STATIONARY",
    "STRAIGHT",
    "WORLD_CHANGES",
    "WORLD_V2_OPTIONS",
    "WORLD_VERSION",
    "OracleConfig",
    "OracleFutures",
    "SyntheticOracle",
    "SyntheticWorld",
    "SyntheticWorldConfig",
    "classify_maneuver",
    "compliance_stats",
    "generate_scene",
    "generate_world",
]
