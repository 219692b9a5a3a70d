# The synthetic world of the paper tables at the 2000-step protocol (benchmarks/README.md, "Paper tables"):
# the CPU geometry (64 x 64 rasters at 1 m/px, the paper's extent around the actor), every 10th time step,
# train and val as the committed 2000-step tables split them (38 and 5 scenes: scenes 0-37 and 38-42) and a
# test split of 160 scenes (43-202) instead of 5, so that every claim's ratio has a 95% bootstrap interval
# over test scenes within about +-0.05 (measured: benchmarks/README.md, "How many test scenes the claims need").
# Splits go by scene index; the counts (val_scenes, test_scenes) keep train and val where they were, where a
# larger test_fraction would have moved scenes out of train. Written by `paper_tables --write-data`:
#   python -m benchmarks.paper_tables --data-config benchmarks/synthetic_tables.yaml --write-data \
#     --data-root /work/exp/synth_tables ...
data:
  root: data/synth_tables
  batch_size: 32
  num_workers: 0
  shuffle_buffer: 500
  seed: 0
  synthetic:
    scenes: 203
    seed: 0
    val_scenes: 5
    test_scenes: 160
    time_stride: 10
    scenes_per_shard: 2
    workers: 1
    raster_height: 64
    raster_width: 64
    raster_resolution: 1.0
    raster_origin: [10, 32]
    field_height: 150
    field_width: 100
    field_resolution: 1.0
    field_origin: [50, 50]
