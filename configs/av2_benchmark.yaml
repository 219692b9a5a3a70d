# SC-GAN-l2 at the CPU size in the Argoverse 2 benchmark layout (50 past states and 60 future points at
# 10 Hz, the focal track): the critic rasterizes every 10th future point (the six 1 s points).
#   python -m scgan_zoo data av2 --root /path/to/av2 --out data/av2_benchmark \
#     --history_steps 50 --history_dt 0.1 --future_steps 60 --future_dt 0.1 --targets focal \
#     --raster_height 64 --raster_width 64 --raster_resolution 1.0 --raster_origin "[10, 32]" \
#     --field_height 150 --field_width 100 --field_resolution 1.0 --field_origin "[50, 50]"
#   python -m scgan_zoo fit --config configs/av2_benchmark.yaml
#   python -m scgan_zoo test --config configs/av2_benchmark.yaml --ckpt_path runs/av2_benchmark/checkpoints/last.ckpt
#   python -m scgan_zoo predict --config configs/av2_benchmark.yaml --ckpt_path CKPT --data.predict_split test
# (validation and test also log the leaderboard's minADE/minFDE/miss rate/brier-minFDE at K = 1 and 6;
# `predict` writes the challenge's submission file with every scenario of the split: the focal track of each,
# of any type; `validate`/`test` refuse the test split, which has no futures.) Training reads the vehicles and
# buses with their whole future observed (train_object_types, train_require_future): SC-GAN's domain.
# benchmarks/av2_benchmark.py runs it on the shared sample.
seed_everything: 0
trainer:
  accelerator: auto
  devices: 1                     # --trainer.devices 2 runs DDP (CPU: gloo) with the same config
  strategy: ddp_find_unused_parameters_true   # what GAN training under DDP needs (see TrajectoryGAN)
  max_steps: 150                 # generator steps (each takes n_critic = 3 training batches)
  check_val_every_n_epoch: 1
  log_every_n_steps: 10          # counts training batches (critic steps)
  enable_progress_bar: true
  default_root_dir: runs/av2_benchmark
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args:
      save_dir: runs/av2_benchmark
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        save_last: true
        every_n_train_steps: 50   # generator steps
        save_top_k: -1
    - class_path: scgan_zoo.tasks.AV2SubmissionWriter
      init_args:
        output_file: runs/av2_benchmark/submission.parquet
        k: 6                     # modes per track, from the predict samples (k-means over their endpoints)
model:
  class_path: scgan_zoo.tasks.TrajectoryGAN
  init_args:
    model:
      class_path: scgan_zoo.models.SCGAN
      init_args:
        height: null            # the raster geometry: null = the data's (data section or manifest)
        width: null
        resolution: null
        origin: null
        sigma: 2.0
        noise_dim: 8
        backbone: mobilenetv3_small_050
        generator_history_hidden: [64]
        generator_decoder_hidden: [128]
        generator_output: cv_residual        # not in the paper: residual on constant velocity
        generator_noise_injection: every_layer   # not in the paper: z at every decoder layer
        critic_base_channels: 16
        critic_num_blocks: 4
        critic_state_channels: 8
        critic_head: full                # DCGAN: one conv over the whole last map
        critic_future_stride: 10         # the critic sees the 1 s points (6 of the 60)
    generator_optimizer:
      class_path: torch.optim.Adam
      init_args:
        lr: 0.0005
        betas: [0.5, 0.9]
    critic_optimizer:
      class_path: torch.optim.Adam
      init_args:
        lr: 0.0005
        betas: [0.5, 0.9]
    n_critic: 3
    gradient_penalty_weight: 10.0
    variety_loss_weight: 10.0
    variety_samples: 3
    eval_samples: 20
    predict_samples: 20
    leaderboard: true            # also minADE/minFDE/MR/brier-minFDE at K = 1, 6 in validation/test
data:
  root: data/av2_benchmark
  batch_size: 32
  num_workers: 2
  shuffle_buffer: 500
  seed: 0
  synthetic: null
  train_require_future: true     # the challenge's conversion also holds targets without a future (test split)
  train_object_types: [vehicle, bus]   # focal tracks can be pedestrians or cyclists: predicted, not trained on
