# configs/data/synthetic.yaml in the synthetic world of version 2 (before world version 3 chose its defaults from
# the gap table against real roads): the world of the committed synthetic tables and of the zoo's synthetic
# checkpoints trained before version 3 (each record and model card says its version: 1 or 2; version 1 differs
# from 2 only where stop signs hold traffic). `scgan_zoo.sources.synthetic.WORLD_V2_OPTIONS` in Python.
#   python -m scgan_zoo fit --config configs/models/scgan.yaml --config configs/data/synthetic_world_v2.yaml
data:
  root: data/synth_world_v2
  batch_size: 64
  num_workers: 4
  shuffle_buffer: 2000
  seed: 0
  synthetic:
    scenes: 2000
    seed: 0
    time_stride: 5
    scenes_per_shard: 8
    workers: 4
    world:
      maneuver_weights: [1.0, 1.0, 1.0]
      red_light_probability: 0.0
      lane_change_probability: 0.0
      yield_to_oncoming: false
      curved_arm_probability: 0.0
      arm_curvature: [0.005, 0.02]
      arm_angle_jitter: 0.0
