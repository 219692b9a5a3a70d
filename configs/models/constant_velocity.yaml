# Constant velocity: the last observed speed and heading held for 4 s. Nothing to train: run
#   python -m scgan_zoo test --config configs/models/constant_velocity.yaml [--config configs/data/av2.yaml]
# (validate and predict work too; fit is refused). Every paper table has it as a row.
seed_everything: 0
trainer:
  accelerator: auto
  devices: 1
  strategy: auto
  default_root_dir: runs/constant_velocity
  logger: false
  callbacks:
    - class_path: scgan_zoo.tasks.PredictionWriter
      init_args:
        output_dir: runs/constant_velocity/predictions
        overwrite: true
model:
  class_path: scgan_zoo.tasks.ForecastEvaluation
  init_args:
    model:
      class_path: scgan_zoo.models.ConstantVelocity
      init_args:
        time_layout: null        # the time layout: null = the data's (data section or manifest)
        fit: constant_velocity   # or linear (configs/models/linear_fit.yaml)
    eval_samples: 20
    predict_samples: 20
data:
  root: data/synth
  batch_size: 64
  num_workers: 4
  shuffle_buffer: 2000
  seed: 0
  synthetic:                     # written to `root` first if it holds no dataset (paper-size rasters)
    scenes: 2000
    seed: 0
    time_stride: 5
    scenes_per_shard: 8
    workers: 4
