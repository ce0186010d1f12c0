# @package _global_
# The backbone of `make demo-train`: backbone_mini's network on the short demo drives, sized so the
# whole demo (data, pairs, backbone, cache, matcher, evaluation) fits in 30 minutes on 2 cores.
#   dfgat-train-backbone experiment=backbone_demo data=synthetic_demo
defaults:
  - backbone_mini
  - override /data: synthetic_demo
  - _self_

tags: [backbone, demo]
trainer:
  max_epochs: 6
  check_val_every_n_epoch: 3
