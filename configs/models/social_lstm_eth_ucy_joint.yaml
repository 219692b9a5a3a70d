# Social-LSTM for the ETH/UCY pedestrian benchmark trained as the original trains it (Alahi et al. 2016: every
# pedestrian of a frame sequence rolled out together and scored, on the ground truth, the pooling grid on world
# axes), at the released Social-GAN budget of windows. The settings of social_lstm_eth_ucy.yaml (bivariate
# Gaussian NLL, RMSprop lr 0.003, grid 8 x 8 over 2 m, clipping 10), and where that config differs:
#   data.batch_by: window       a batch is 64 whole windows (every pedestrian of a window with its future)
#   frame: world                world axes (the original's grid; the origin stays the target at t_c)
#   teacher_forcing: window     one roll-out per window, every pedestrian on its ground truth and scored
#                               (social_lstm_eth_ucy.yaml: the target alone, its neighbours on their means)
#   max_steps 9012              sgan's iterations of 64 windows (social_lstm_eth_ucy.yaml: 9012 batches of 64
#                               pedestrians, each rolling its whole window out)
# Evaluation (val/nll, the samples) is per target in both.
#   python -m scgan_zoo data ethucy --root ../shared/data/eth_ucy --out data/eth_ucy
#   python -m scgan_zoo fit --config configs/models/social_lstm_eth_ucy_joint.yaml --data.root data/eth_ucy/eth
seed_everything: 0
trainer:
  accelerator: auto
  devices: 1
  strategy: auto
  max_steps: 9012                # optimizer steps (= training batches of 64 windows; SGAN-20VP-20's iterations)
  val_check_interval: 1000       # training batches between validations
  check_val_every_n_epoch: null
  log_every_n_steps: 50          # training batches
  gradient_clip_val: 10.0        # gradient norm clipping (quancore/social-lstm --grad_clip 10)
  gradient_clip_algorithm: norm
  default_root_dir: runs/social_lstm_eth_ucy_joint
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args:
      save_dir: runs/social_lstm_eth_ucy_joint
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        save_last: true
        every_n_train_steps: 2000   # optimizer steps (= batches)
        save_top_k: -1
    - class_path: scgan_zoo.tasks.PredictionWriter
      init_args:
        output_dir: runs/social_lstm_eth_ucy_joint/predictions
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
        frame: world
        teacher_forcing: window
    optimizer:
      class_path: torch.optim.RMSprop
      init_args:
        lr: 0.003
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
