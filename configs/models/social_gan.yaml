# Social-GAN (Gupta et al. 2018) baseline of Table II: LSTM encoder-decoder + PoolHiddenNet generator,
# LSTM critic (sgan's d_type='local'), variety loss best of 20 with weight 1 (SGAN-20VP-20).
# Trained like every zoo GAN with WGAN-GP (lambda 10, n_critic 3, Adam) for a fair comparison;
# the original used the BCE GAN loss and Adam 1e-3 (see scgan_zoo/models/social_gan.py).
# Paper settings otherwise: batch 64, WGAN-GP lambda 10, 3 critic steps per generator step, Adam.
#   python -m scgan_zoo fit --config configs/models/social_gan.yaml [--config configs/data/av2.yaml]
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
  default_root_dir: runs/social_gan
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args:
      save_dir: runs/social_gan
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        save_last: true
        every_n_train_steps: 2000   # generator steps
        save_top_k: -1
    - class_path: scgan_zoo.tasks.PredictionWriter
      init_args:
        output_dir: runs/social_gan/predictions
        overwrite: true
model:
  class_path: scgan_zoo.tasks.TrajectoryGAN
  init_args:
    model:
      class_path: scgan_zoo.models.SocialGAN
      init_args:
        embedding_dim: 16
        encoder_hidden_dim: 32
        decoder_hidden_dim: 32
        mlp_dim: 64
        bottleneck_dim: 32
        pool_mlp_dim: 512
        noise_dim: 8
        pool_every_timestep: false
        critic_embedding_dim: 16
        critic_hidden_dim: 64
        critic_mlp_dim: 64
        time_layout: null        # the time layout: null = the data's (data section or manifest)
        noise_mix: sample          # one noise draw per pedestrian (window: sgan's global noise, per window)
        critic_pooling: local      # sgan's d_type 'local' (global: the released models', needs data.batch_by window)
        input_frame: actor         # the actor frame, velocity inputs (sgan: world axes, step displacements)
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
    variety_loss_weight: 1.0
    variety_samples: 20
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
