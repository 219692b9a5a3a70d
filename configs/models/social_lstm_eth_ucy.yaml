# Social-LSTM for the ETH/UCY pedestrian benchmark (leave-one-out, 8 observed / 12 predicted at 0.4 s), as
# the Social-GAN paper's S-LSTM row: the Social-LSTM paper's training (bivariate Gaussian NLL, RMSprop lr 0.003,
# grid 8 x 8; Alahi et al. 2016, Sec. 4), gradient clipping at norm 10 (quancore/social-lstm), and the
# pedestrian neighbourhood of sgan's own SocialPooling (neighborhood_size 2.0 m, grid_size 8; sgan/models.py)
# instead of the 32 m the vehicle configs use. Batch 64.
#   python -m scgan_zoo data ethucy --root ../shared/data/eth_ucy --out data/eth_ucy
#   python -m scgan_zoo fit --config configs/models/social_lstm_eth_ucy.yaml --data.root data/eth_ucy/eth
seed_everything: 0
trainer:
  accelerator: auto
  devices: 1
  strategy: auto
  max_steps: 9012                # optimizer steps (= training batches; SGAN-20VP-20's iterations)
  val_check_interval: 1000       # training batches between validations
  check_val_every_n_epoch: null
  log_every_n_steps: 50          # training batches
  gradient_clip_val: 10.0        # gradient norm clipping (quancore/social-lstm --grad_clip 10)
  gradient_clip_algorithm: norm
  default_root_dir: runs/social_lstm_eth_ucy
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args:
      save_dir: runs/social_lstm_eth_ucy
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        save_last: true
        every_n_train_steps: 2000   # optimizer steps (= batches)
        save_top_k: -1
    - class_path: scgan_zoo.tasks.PredictionWriter
      init_args:
        output_dir: runs/social_lstm_eth_ucy/predictions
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
        neighborhood_size: 2.0     # metres: the side of the pooling grid (sgan SocialPooling)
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
  root: data/eth_ucy/eth
  batch_size: 64
  num_workers: 2
  shuffle_buffer: 2000
  seed: 0
  synthetic: null
