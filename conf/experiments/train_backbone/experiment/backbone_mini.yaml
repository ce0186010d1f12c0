# @package _global_
# A CPU-sized backbone trained from scratch on the synthetic dataset (2 cores, about 30 minutes).
#   dfgat-train-backbone experiment=backbone_mini
defaults:
  - override /data: synthetic
  - override /model/backbone@model.backbone: backbone_mini
  - override /trainer: cpu

tags: [backbone, mini]
torch_threads: 1  # the second core builds the next batches' pyramids
trainer:
  max_epochs: 4
  check_val_every_n_epoch: 2
  log_every_n_steps: 20
datamodule:
  batch_size: 1
  num_workers: 1
model:
  optimizer:
    lr: 1.0e-3
  scheduler:
    gamma: 0.8
