# Quickstart: a small SC-GAN-l2 (SC-GAN + the variety loss) on the built-in synthetic world, a few
# minutes on a 2-core CPU. The variety loss (best of 3 samples, weight 10) is what makes such a short
# run learn useful trajectories; configs/models/scgan.yaml is the pure adversarial SC-GAN.
#   python -m scgan_zoo fit --config configs/quickstart.yaml
# The paper-size settings are in configs/models/scgan.yaml. Here the raster keeps the paper's extent
# (~54 m ahead, 10 m behind, 32 m to each side) at 1 m/px instead of 0.2 m/px, and the networks are small.
seed_everything: 0
trainer:
  accelerator: auto
  devices: 1                     # --trainer.devices 2 runs DDP (CPU: gloo) with the same config
  strategy: ddp_find_unused_parameters_true   # what GAN training under DDP needs (see TrajectoryGAN)
  max_steps: 150                 # generator steps (each takes n_critic = 3 training batches)
  check_val_every_n_epoch: 1
  log_every_n_steps: 10          # counts training batches (critic steps)
  enable_progress_bar: true
  default_root_dir: runs/quickstart
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args:
      save_dir: runs/quickstart
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        dirpath: runs/quickstart/checkpoints   # last.ckpt + one every 50 generator steps
        save_last: true
        every_n_train_steps: 50   # generator steps
        save_top_k: -1
    - class_path: scgan_zoo.tasks.PredictionWriter
      init_args:
        output_dir: runs/quickstart/predictions
        overwrite: true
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
        critic_future_stride: 1          # rasterize every n-th future point (1: all, the paper's)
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
data:
  root: data/quickstart
  batch_size: 32
  num_workers: 2
  epoch_batches: 150           # training batches per epoch: validation every 50 generator steps
  shuffle_buffer: 500
  seed: 0
  synthetic:                   # written to `root` first if it holds no dataset
    scenes: 36
    seed: 0
    time_stride: 10
    scenes_per_shard: 2
    workers: 2
    raster_height: 64
    raster_width: 64
    raster_resolution: 1.0
    raster_origin: [10, 32]
    field_height: 150
    field_width: 100
    field_resolution: 1.0
    field_origin: [50, 50]
