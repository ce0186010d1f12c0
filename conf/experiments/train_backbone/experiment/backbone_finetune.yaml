# @package _global_
# Fine-tune the shipped backbone (or `init_weights=<bundle or checkpoint>`) on your own drive: the
# shipped architecture (backbone_transfer), the train part of protocol=own_finetune (the first 65 % of
# the drive), a tenth of the from-scratch learning rate, a few epochs, augmented for a short drive. About 10 minutes on 2 CPU
# cores for a 200-scan drive (~150 train pairs). dfgat-recipe recipe=finetune runs it with the other stages.
#   dfgat-train-backbone experiment=backbone_finetune data.drive=lab
#   dfgat-train-backbone experiment=backbone_finetune data.drive=lab init_weights=logs/finetune/lab/weights.pt
defaults:
  - backbone_transfer
  - override /data: own
  - override /protocol: own_finetune
  - _self_

tags: [backbone, finetune]
init_weights: shipped
# the best epoch by val registration success (keypoints + RANSAC, sources at random headings), the
# yardstick the recipe keeps a network by; the recipe then keeps it only if it beats the start on val
monitor: val/selection  # success, ties broken by the inlier ratio (a short drive's val pairs saturate)
trainer:
  max_epochs: 4
  check_val_every_n_epoch: 1
  limit_val_batches: null
  log_every_n_steps: 10
datamodule:
  # a short drive (30-300 pairs) teaches without overfitting only with more variety: full-circle
  # headings and small tilts (as everywhere), sparser scans and shorter ranges, seeded per epoch
  augmentation:
    roll_pitch_range_deg: 5.0
    dropout: [0.0, 0.5]
    range_cut_quantile: [0.6, 1.0]
  eval_augmentation: {yaw_range_deg: 180.0, roll_pitch_range_deg: 0.0, jitter_std: 0.0, rotate_ref: false}
callbacks:
  real_pairs: null  # your drive's own val split is the yardstick here
model:
  optimizer:
    lr: 1.0e-4
  scheduler:
    gamma: 0.8
