# Argoverse 2 in the motion-forecasting benchmark's layout: 5 s of history (50 states) and 6 s of future
# (60 points) at 10 Hz, one sample per scenario (the focal track at t_c = 4.9 s), written by
#   python -m scgan_zoo data av2 --root /path/to/av2/motion-forecasting --out data/av2_benchmark \
#     --history_steps 50 --history_dt 0.1 --future_steps 60 --future_dt 0.1 --targets focal --workers 8
# (--targets scored for the multi-agent protocol). Every model takes the layout from the manifest; the
# rasterizing critics need critic_future_stride: 10 (configs/av2_benchmark.yaml).
data:
  root: data/av2_benchmark
  batch_size: 64
  num_workers: 4
  shuffle_buffer: 2000
  seed: 0
  synthetic: null
