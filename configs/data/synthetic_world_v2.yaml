# The synthetic world of version 2 (before its defaults were chosen from the gap table against real roads,
# world version 3): add it after a data config to train or evaluate on the world the zoo's synthetic
# checkpoints of 0.2 and the committed synthetic tables saw (their world: version 1 or 2, see each record), e.g.
#   python -m scgan_zoo fit --config configs/quickstart.yaml --config configs/data/synthetic_world_v2.yaml
# (`scgan_zoo.sources.synthetic.WORLD_V2_OPTIONS`; it replaces any other `world` overrides of the config before it).
data:
  synthetic:
    world:
      maneuver_weights: [1.0, 1.0, 1.0]
      red_light_probability: 0.0
      lane_change_probability: 0.0
      yield_to_oncoming: false
      curved_arm_probability: 0.0
      arm_curvature: [0.005, 0.02]
      arm_angle_jitter: 0.0
