# @package _global_
# The campaign's backbone (recipe=campaign): the shipped architecture (backbone_transfer: backbone_mini
# on a 0.5 m first voxel) warm-started from the shipped backbone, trained on the campaign's mix
# (data=synthetic_campaign: streets of the spinning presets and the rosette, storeys of the
# solid-state grid, the rosette and the wide-field heads, randomised sensors; protocol=campaign: pairs
# by predicted overlap). Sized for chunks of a few hours on 2 CPU cores, resumed across sessions:
# - an epoch is `limit_train_batches` steps (1,600 of the 4,645 train pairs: about 11 minutes at
#   the 2.4 steps a second measured here), each epoch's pairs and rotations
#   drawn from [seed, epoch] (datamodule.epoch_seed), so a run resumed at an epoch's end repeats the
#   uninterrupted one and a kill costs at most the epoch in progress;
# - the learning rate starts where the shipped backbone's schedule left it (1e-3 x 0.8^4, about 4e-4)
#   and decays by 0.92 an epoch (24 epochs, 38,400 steps, about 5 hours here);
# - validated every epoch on 60 synthetic val pairs spread over the four val drives (sources at random
#   headings), the checkpoint kept by val/selection, and on the shared real dev drives (5 pairs a
#   drive, real/ in the log: a yardstick, never the selection).
#   dfgat-train-backbone experiment=backbone_campaign
#   dfgat-recipe recipe=campaign               # with its data, the matcher, the bundle
defaults:
  - backbone_transfer
  - override /data: synthetic_campaign
  - override /protocol: campaign
  - _self_

tags: [backbone, campaign]
init_weights: shipped
monitor: val/selection
trainer:
  max_epochs: 24
  limit_train_batches: 1600
  check_val_every_n_epoch: 1
  limit_val_batches: null
  log_every_n_steps: 20
datamodule:
  max_eval_pairs: 60
  epoch_seed: ${seed}
  augmentation:
    roll_pitch_range_deg: 3.0
    dropout: [0.0, 0.3]
    range_cut_quantile: [0.7, 1.0]
  eval_augmentation: {yaw_range_deg: 180.0, roll_pitch_range_deg: 0.0, jitter_std: 0.0, rotate_ref: false}
model:
  optimizer:
    lr: 4.0e-4
  scheduler:
    gamma: 0.92
