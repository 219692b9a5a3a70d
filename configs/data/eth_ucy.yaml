# One ETH/UCY leave-one-out scene (here ETH) as written by
#   python -m scgan_zoo data ethucy --root ../shared/data/eth_ucy --out data/eth_ucy
# (every scene folder -> data/eth_ucy/<scene>), then for example:
#   python -m scgan_zoo fit --config configs/models/social_gan.yaml --config configs/data/eth_ucy.yaml
# The models take the data's time layout (8 observed, 12 predicted, 0.4 s) from the manifest.
data:
  root: data/eth_ucy/eth
  batch_size: 64
  num_workers: 2
  shuffle_buffer: 2000
  seed: 0
  synthetic: null
