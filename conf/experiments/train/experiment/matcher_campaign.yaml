# @package _global_
# The campaign's matcher (recipe=campaign): the shipped matcher's architecture (demo: width 64, 5
# layers) and loss (the balanced gap loss), warm-started from the shipped matcher, on the campaign
# backbone's keypoint cache of the campaign's pairs (data=synthetic_campaign protocol=campaign
# cache_name=campaign: 512 keypoints a scan; `datamodule.num_keypoints` 256 or 512 takes the best
# scored). No fixed length: validated every epoch (all 875 val pairs), the learning rate divided by 3
# when val F1 has not risen for 2 epochs, and the run stopped when it has not risen for 5 (the
# issue's stop signal), at most 60 epochs of 150 steps (1,200 of the 4,645 train pairs an epoch,
# each epoch's from [seed, epoch]).
#   dfgat-train experiment=matcher_campaign datamodule.num_keypoints=512
defaults:
  - demo
  - override /data: synthetic_campaign
  - override /protocol: campaign
  - override /model/loss: gap_balanced
  - override /model/lr_schedule: plateau
  - _self_

tags: [matcher, campaign]
init_weights: shipped
cache_name: campaign
monitor: val/f1
trainer:
  max_epochs: 60
  limit_train_batches: 150
  check_val_every_n_epoch: 1
datamodule:
  num_keypoints: 256
model:
  optimizer:
    lr: 5.0e-4
callbacks:
  early_stopping:
    _target_: lightning.pytorch.callbacks.EarlyStopping
    monitor: val/f1
    mode: max
    patience: 5
    min_delta: 0.001
