# Social-GAN trained as sgan's code trained the released SGAN-20VP-20 models (Gupta et al. 2018), for the
# ETH/UCY benchmark (leave-one-out, 8 observed / 12 predicted at 0.4 s):
#   python -m scgan_zoo data ethucy --root ../shared/data/eth_ucy --out data/eth_ucy
#   python -m scgan_zoo fit --config configs/models/social_gan_20vp20_released.yaml --data.root data/eth_ucy/eth
# The training settings of social_gan_20vp20.yaml (their sources are listed there: BCE loss with sgan's label
# noise, no penalty, Adam 1e-4 / 1e-3 with default betas, 1 : 1 steps, generator clipping 2.0, l2 weight 1,
# best of 20, 9012 iterations) and, where that config deviates from sgan, sgan's own (sgan scripts/train.py,
# sgan/models.py):
#   data.batch_by: window        a batch is 64 whole windows (sgan's batches of sequences), not 64 pedestrians
#   noise_mix: window            one noise draw per window, shared by its pedestrians (noise_mix_type 'global')
#   critic_pooling: global       the critic pools every pedestrian's encoded past + future over its window at
#                                the first observed positions (d_type 'global', hidden layer 512 = pool_mlp_dim)
#   input_frame: sgan            world axes (no rotation into the pedestrian's heading), step displacements in
#                                metres as the LSTM inputs (obs_traj_rel), the first one 0
#   variety_loss_form: sgan_window  per window the sample best for all its pedestrians, summed over the windows
# Checkpoint selection (benchmarks/eth_ucy.py): on the whole validation split (--val-batches 1.0, its default).
seed_everything: 0
trainer:
  accelerator: auto
  devices: 1
  strategy: ddp_find_unused_parameters_true
  max_steps: 9012                # generator steps (1 training batch of 64 windows each)
  val_check_interval: 1000       # training batches between validations
  check_val_every_n_epoch: null
  log_every_n_steps: 50          # training batches
  default_root_dir: runs/social_gan_20vp20_released
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args:
      save_dir: runs/social_gan_20vp20_released
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        save_last: true
        every_n_train_steps: 2000   # generator steps
        save_top_k: -1
    - class_path: scgan_zoo.tasks.PredictionWriter
      init_args:
        output_dir: runs/social_gan_20vp20_released/predictions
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
        bottleneck_dim: 8
        pool_mlp_dim: 512
        noise_dim: 8
        pool_every_timestep: false
        critic_embedding_dim: 16
        critic_hidden_dim: 48
        critic_mlp_dim: 64
        time_layout: null        # the time layout: null = the data's (data section or manifest)
        noise_mix: window
        critic_pooling: global
        input_frame: sgan
    generator_optimizer:
      class_path: torch.optim.Adam
      init_args:
        lr: 0.0001
        betas: [0.9, 0.999]
    critic_optimizer:
      class_path: torch.optim.Adam
      init_args:
        lr: 0.001
        betas: [0.9, 0.999]
    n_critic: 1
    gradient_penalty_weight: 0.0
    adversarial_loss: bce
    generator_clip_norm: 2.0
    variety_loss_weight: 1.0
    variety_loss_form: sgan_window
    variety_samples: 20
    eval_samples: 20
    predict_samples: 20
data:
  root: data/eth_ucy/eth
  batch_size: 64                 # windows (batch_by: window)
  batch_by: window
  num_workers: 2
  shuffle_buffer: 2000           # windows
  seed: 0
  synthetic: null
