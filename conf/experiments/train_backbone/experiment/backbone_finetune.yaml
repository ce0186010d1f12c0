# @package _global_
# Fine-tune the shipped backbone (or `init_weights=<bundle or checkpoint>`) on your own drive: the
# shipped architecture (backbone_transfer), the train part of protocol=own_finetune (the first 65 % of
# the drive), a tenth of the from-scratch learning rate, a few epochs. About 10 minutes on 2 CPU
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
monitor: val/inlier_ratio
trainer:
  max_epochs: 3
  check_val_every_n_epoch: 1
  limit_val_batches: 20
  log_every_n_steps: 10
callbacks:
  real_pairs: null  # your drive's own val split is the yardstick here
model:
  optimizer:
    lr: 1.0e-4
  scheduler:
    gamma: 0.8
