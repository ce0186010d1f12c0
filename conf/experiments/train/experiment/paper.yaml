# @package _global_
# The paper's matcher and schedule, for a GPU: width 128, 4 heads, 9 layers, K = 256, Adam 1e-3 then
# 1e-4 from epoch 15, bf16 autocast. Use the cache of a backbone_kitti extraction (global width 2048).
#   dfgat-train experiment=paper data=kitti data.root=/data/kitti protocol=dfgat
defaults:
  - override /trainer: gpu

tags: [matcher, paper]
cache_features:
  descriptor_dim: 32
  global_dim: 2048  # backbone_kitti: 128 * 2^4
trainer:
  max_epochs: 30
  check_val_every_n_epoch: 1
  log_every_n_steps: 50
datamodule:
  batch_size: 16
  num_workers: 8
  num_keypoints: 256
model:
  matcher:
    width: 128
    gnn:
      heads: 4
      num_layers: null  # the schedule's 9 layers
  optimizer:
    lr: 1.0e-3
  scheduler:
    milestones: [15]
    gamma: 0.1
