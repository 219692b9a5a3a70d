# Social-LSTM (Alahi et al. 2016) baseline of Table II: social pooling grid, bivariate Gaussian NLL
# (maximum likelihood, no critic). RMSprop lr 0.003 (paper Sec. 4) and gradient clipping at norm 10
# (public PyTorch code, quancore/social-lstm), see scgan_zoo/models/social_lstm.py.
# Batch 64 as the other zoo models.
#   python -m scgan_zoo fit --config configs/models/social_lstm.yaml [--config configs/data/av2.yaml]
# One optimizer step per batch: max_steps 150000 = the training batches of the GANs' 50000 generator steps.
# Multi-GPU: add --trainer.devices N (strategy auto then picks DDP).
seed_everything: 0
trainer:
  accelerator: auto
  devices: 1
  strategy: auto
  max_steps: 150000              # optimizer steps (= training batches)
  val_check_interval: 3000       # training batches between validations
  check_val_every_n_epoch: null
  log_every_n_steps: 50          # training batches
  gradient_clip_val: 10.0        # gradient norm clipping (quancore/social-lstm --grad_clip 10)
  gradient_clip_algorithm: norm
  default_root_dir: runs/social_lstm
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args:
      save_dir: runs/social_lstm
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        save_last: true
        every_n_train_steps: 6000   # optimizer steps (= batches)
        save_top_k: -1
    - class_path: scgan_zoo.tasks.PredictionWriter
      init_args:
        output_dir: runs/social_lstm/predictions
        overwrite: true
model:
  class_path: scgan_zoo.tasks.SocialLSTMTask
  init_args:
    model:
      class_path: scgan_zoo.models.SocialLSTM
      init_args:
        embedding_dim: 64
        hidden_dim: 128
        grid_size: 8
        neighborhood_size: 32.0
        time_layout: null        # the time layout: null = the data's (data section or manifest)
        frame: actor             # the grid on the target's actor-frame axes (world: the original's world axes)
        teacher_forcing: target  # the target on its ground truth, neighbours on their means (window: all, needs data.batch_by window)
    optimizer:
      class_path: torch.optim.RMSprop
      init_args:
        lr: 0.003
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
