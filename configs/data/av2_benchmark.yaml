# Argoverse 2 in the motion-forecasting benchmark's layout: 5 s of history (50 states) and 6 s of future
# (60 points) at 10 Hz, one sample per scenario of every split (the focal track at t_c = 4.9 s, step 49, of
# any type and speed; the test split's without a future), written from the dataset's train/val/test folders by
#   python -m scgan_zoo data av2 --root /path/to/av2/motion-forecasting --out data/av2_benchmark \
#     --history_steps 50 --history_dt 0.1 --future_steps 60 --future_dt 0.1 --targets focal --workers 8
# (--targets scored: one sample per scored track, the multi-agent protocol). Every model takes the layout from
# the manifest; the rasterizing critics need critic_future_stride: 10 (configs/av2_benchmark.yaml).
data:
  root: data/av2_benchmark
  batch_size: 64
  num_workers: 4
  shuffle_buffer: 2000
  seed: 0
  synthetic: null
  train_require_future: true     # train on whole observed futures only (the test split has none)
  train_object_types: [vehicle, bus]   # the zoo's raster models are vehicle models; other focal types are predicted only
