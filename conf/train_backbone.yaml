# dfgat-train-backbone: the D3Feat-style KPConv backbone, trained from scratch.
#   dfgat-train-backbone experiment=backbone_mini                  # CPU-sized, on the synthetic data
#   dfgat-train-backbone experiment=backbone_kitti trainer=gpu data=kitti data.root=/data/kitti
#   dfgat-train-backbone ckpt_path=logs/.../checkpoints/last.ckpt   # resume
defaults:
  - _self_
  - paths: default
  - hydra: default
  - data: synthetic
  - protocol: standard
  - datamodule: backbone_pairs
  - model/backbone@model.backbone: backbone_mini
  - model/backbone_loss: circle
  - trainer: cpu
  - logger: csv
  - callbacks: default
  - debug: null
  - experiment: null

task_name: train_backbone
tags: [backbone]
seed: 0
torch_threads: null  # threads for the network's CPU maths; null = torch's default
train: true
test: true
ckpt_path: null
init_weights: null  # fine-tuning: a weights bundle (`shipped` = the shipped one) or a checkpoint whose network starts the run
monitor: val/inlier_ratio  # model selection: success ties at 100 % on the synthetic val split within epochs
optimized_metric: val/success_best

model:
  _target_: dfgat.lit.backbone_module.BackboneModule
  optimizer:
    _target_: torch.optim.Adam
    _partial_: true
    lr: 1.0e-3
    weight_decay: 1.0e-4
  scheduler:
    _target_: torch.optim.lr_scheduler.ExponentialLR
    _partial_: true
    gamma: 0.95
  positive_radius: 0.45     # 1.5 voxels of 0.30 m
  max_correspondences: 512
  num_keypoints: 250        # D3Feat's registration protocol
  keypoint_radius: 0.9
  inlier_radius: 1.0        # GeoTransformer's KITTI setting
  ransac_distance: 0.6
  ransac_iterations: 50000

# this command's experiments only (conf/experiments/train_backbone/experiment/): another command's experiment
# is refused when the config is composed, with this command's choices listed
hydra:
  searchpath:
    - pkg://dfgat.conf.experiments.train_backbone
