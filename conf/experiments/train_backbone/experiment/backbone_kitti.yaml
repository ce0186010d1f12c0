# @package _global_
# D3Feat's KITTI size and schedule, for a GPU.
#   dfgat-train-backbone experiment=backbone_kitti data=kitti data.root=/data/kitti
defaults:
  - override /model/backbone@model.backbone: backbone_kitti
  - override /trainer: gpu

tags: [backbone, kitti]
trainer:
  max_epochs: 150
  check_val_every_n_epoch: 5
  gradient_clip_val: 100.0
datamodule:
  batch_size: 1
  num_workers: 8
model:
  optimizer:
    _target_: torch.optim.SGD
    _partial_: true
    lr: 1.0e-2
    momentum: 0.98
    weight_decay: 1.0e-6
  scheduler:
    gamma: 0.9716  # 0.1 ** (1 / 80): a tenfold decay every 80 epochs
