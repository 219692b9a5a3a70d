# SC-GAN-l2 at the CPU size in the INTERPRET challenge's layout (10 past states and 30 future points at 10 Hz,
# the INTERACTION dataset): the critic rasterizes every 5th future point (the six 2 Hz points, the paper's spacing).
#   python -m scgan_zoo data interaction --root /path/to/INTERACTION --out data/interaction --split hash \
#     --time_stride 10 --scenes_per_shard 1 \
#     --raster_height 64 --raster_width 64 --raster_resolution 1.0 --raster_origin "[10, 32]" \
#     --field_height 150 --field_width 100 --field_resolution 1.0 --field_origin "[50, 50]"
#   python -m scgan_zoo fit --config configs/interaction.yaml
#   python -m scgan_zoo test --config configs/interaction.yaml --ckpt_path runs/interaction/checkpoints/last.ckpt
# (validation and test also log minADE/minFDE/miss rate at K = 1 and 6 over 6 modes made from the samples, with
# Argoverse 2's 2 m miss rule; the challenge's own miss rate is `scgan_zoo.metrics.InterpretFromSamples`, not yet
# logged by the tasks.) benchmarks/README.md: the SC-GAN table on the real dataset.
seed_everything: 0
trainer:
  accelerator: auto
  devices: 1                     # --trainer.devices 2 runs DDP (CPU: gloo) with the same config
  strategy: ddp_find_unused_parameters_true   # what GAN training under DDP needs (see TrajectoryGAN)
  max_steps: 150                 # generator steps (each takes n_critic = 3 training batches)
  check_val_every_n_epoch: 1
  log_every_n_steps: 10          # counts training batches (critic steps)
  enable_progress_bar: true
  default_root_dir: runs/interaction
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args:
      save_dir: runs/interaction
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        save_last: true
        every_n_train_steps: 50   # generator steps
        save_top_k: -1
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
        critic_future_stride: 5          # the critic sees the 2 Hz points (6 of the 30)
        critic_packing: 1                # not in the paper: PacGAN, m rows scored jointly (1: off)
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
    diversity_loss_weight: 0.0     # not in the paper: DSGAN's diversity term (0: off)
    diversity_clip: null           # its clip tau (null: none)
    leaderboard: true            # also minADE/minFDE/MR/brier-minFDE at K = 1, 6 in validation/test
data:
  root: data/interaction
  batch_size: 32
  num_workers: 2
  shuffle_buffer: 500
  seed: 0
  synthetic: null
