# Social-GAN as the released SGAN-20VP-20 models were trained (Gupta et al. 2018, sgan code), for the
# ETH/UCY benchmark (leave-one-out, 8 observed / 12 predicted at 0.4 s):
#   python -m scgan_zoo data ethucy --root ../shared/data/eth_ucy --out data/eth_ucy
#   python -m scgan_zoo fit --config configs/models/social_gan_20vp20.yaml --data.root data/eth_ucy/eth
# Settings and their sources (the arguments stored in the released checkpoints, as a public reproduction
# lists them; sgan scripts/train.py for what they mean):
#   standard GAN loss on logits with sgan's label noise (losses.gan_d_loss / gan_g_loss), no penalty
#   Adam, generator lr 1e-4, discriminator lr 1e-3, default betas (sgan train.py: optim.Adam(..., lr))
#   d_steps 1, g_steps 1 (n_critic 1); batch 64; clipping_threshold_g 2.0; l2_loss_weight 1, best_k 20
#   the l2 term as sgan computes it (variety_loss_form: sgan): squared error of the step displacements,
#   the best of the 20 samples, summed over the batch (sgan sums its per-window minima over the batch's 64
#   windows, so against the batch-averaged adversarial loss it weighs ~64 times its nominal weight)
#   num_iterations 9012 (about 200 epochs of ETH's training windows)
# Deviations: the critic is sgan's d_type 'local' (the released ones are 'global', pooling over the other
# pedestrians' futures, which the zoo's batches do not carry); the variety loss is best of 20 per
# pedestrian (sgan takes, per window, the sample with the lowest error summed over its pedestrians), and
# a batch is 64 pedestrians (sgan's is 64 windows of ~8 pedestrians each).
seed_everything: 0
trainer:
  accelerator: auto
  devices: 1
  strategy: ddp_find_unused_parameters_true
  max_steps: 9012                # generator steps (1 training batch each)
  val_check_interval: 1000       # training batches between validations
  check_val_every_n_epoch: null
  log_every_n_steps: 50          # training batches
  default_root_dir: runs/social_gan_20vp20
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args:
      save_dir: runs/social_gan_20vp20
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        save_last: true
        every_n_train_steps: 2000   # generator steps
        save_top_k: -1
    - class_path: scgan_zoo.tasks.PredictionWriter
      init_args:
        output_dir: runs/social_gan_20vp20/predictions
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
        noise_mix: sample          # one noise draw per pedestrian (window: sgan's global noise, per window)
        critic_pooling: local      # sgan's d_type 'local' (global: the released models', needs data.batch_by window)
        input_frame: actor         # the actor frame, velocity inputs (sgan: world axes, step displacements)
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
    variety_loss_form: sgan
    variety_samples: 20
    eval_samples: 20
    predict_samples: 20
    diversity_loss_weight: 0.0     # not in the paper: DSGAN's diversity term (0: off)
    diversity_clip: null           # its clip tau (null: none)
data:
  root: data/eth_ucy/eth
  batch_size: 64
  num_workers: 2
  shuffle_buffer: 2000
  seed: 0
  synthetic: null
