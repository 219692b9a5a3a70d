# GAN-LSTM-concat-scene baseline (Table I): the LSTM critic's trajectory embedding concatenated
# with a CNN feature vector of the scene raster.
# Paper settings otherwise: batch 64, WGAN-GP lambda 10, 3 critic steps per generator step, Adam;
# the generator's scene raster (300 x 300 at 0.2 m/px) is set by the data.
#   python -m scgan_zoo fit --config configs/models/gan_lstm_concat_scene.yaml [--config configs/data/av2.yaml]
# Multi-GPU: add --trainer.devices N (the strategy below is the one GAN training under DDP needs).
seed_everything: 0
trainer:
  accelerator: auto
  devices: 1
  strategy: ddp_find_unused_parameters_true
  max_steps: 50000               # generator steps (3 training batches each)
  val_check_interval: 3000       # training batches between validations
  check_val_every_n_epoch: null
  log_every_n_steps: 50          # training batches
  default_root_dir: runs/gan_lstm_concat_scene
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args:
      save_dir: runs/gan_lstm_concat_scene
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        save_last: true
        every_n_train_steps: 2000   # generator steps
        save_top_k: -1
    - class_path: scgan_zoo.tasks.PredictionWriter
      init_args:
        output_dir: runs/gan_lstm_concat_scene/predictions
        overwrite: true
model:
  class_path: scgan_zoo.tasks.TrajectoryGAN
  init_args:
    model:
      class_path: scgan_zoo.models.BaselineGAN
      init_args:
        critic_type: lstm_concat_scene
        height: null            # the raster geometry: null = the data's (data section or manifest)
        width: null
        resolution: null
        origin: null
        noise_dim: 32
        backbone: mobilenetv2_100
        generator_history_hidden: [64, 64]
        generator_decoder_hidden: [512, 256]
        generator_output: cv_residual        # not in the paper: residual on constant velocity
        generator_noise_injection: every_layer   # not in the paper: z at every decoder layer
        critic_hidden: [256, 256]
        critic_lstm_hidden: 128
        critic_head_hidden: [128]
        critic_scene_encoder: dcgan
        critic_scene_base_channels: 16
        critic_scene_num_blocks: 5
        critic_norm: layer
        critic_scene_head: full          # DCGAN: one conv over the whole last map
        critic_packing: 1                # not in the paper: PacGAN, m rows scored jointly (1: off)
        raster_channels: 3
        time_layout: null        # the time layout: null = the data's (data section or manifest)
    generator_optimizer:
      class_path: torch.optim.Adam
      init_args:
        lr: 0.0001
        betas: [0.0, 0.9]
    critic_optimizer:
      class_path: torch.optim.Adam
      init_args:
        lr: 0.0001
        betas: [0.0, 0.9]
    n_critic: 3
    gradient_penalty_weight: 10.0
    variety_loss_weight: 0.0
    variety_samples: 3
    eval_samples: 20
    predict_samples: 20
    diversity_loss_weight: 0.0     # not in the paper: DSGAN's diversity term (0: off)
    diversity_clip: null           # its clip tau (null: none)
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
