# @package _global_
# A CPU-sized backbone trained from scratch on the synthetic dataset (2 cores, about 30 minutes).
#   dfgat-train-backbone experiment=backbone_mini
defaults:
  - override /data: synthetic
  - override /model/backbone@model.backbone: backbone_mini
  - override /trainer: cpu

tags: [backbone, mini]
trainer:
  max_epochs: 12
  check_val_every_n_epoch: 4
  limit_val_batches: 24
  log_every_n_steps: 20
datamodule:
  batch_size: 1
  num_workers: 2
model:
  optimizer:
    lr: 1.0e-2
