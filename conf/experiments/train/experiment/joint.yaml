# @package _global_
# Joint end-to-end training (the paper's future work): the backbone fine-tuned through the
# matching loss together with the matcher. Both start from the shipped weights (their architectures:
# backbone_transfer's backbone_mini at a 0.5 m first voxel; the CPU-sized matcher, width 64, 5 layers,
# 256 keypoints, SuperGlue loss); keypoints are chosen on the backbone's dense outputs in every step
# (dfgat.lit.joint_module), from the scans' pairs at random headings. CPU-sized: about 1.5 s a step
# on 2 cores, so an epoch of the ~130 synthetic_demo train pairs takes about 3-4 minutes.
#   dfgat-train experiment=joint data=synthetic_demo
#   dfgat-train experiment=joint data=synthetic_demo model.train_backbone=false   # control: matcher alone, same pairs
#   dfgat-train experiment=joint init_weights=null                                 # both from scratch
# The checkpoint holds both networks: dfgat-eval backbone_ckpt=<ckpt> matcher_ckpt=<ckpt>, or
# python -m dfgat.weights export --backbone <ckpt> --matcher <ckpt> --out joint.pt
defaults:
  - /model/backbone@model.backbone: backbone_mini
  - /model/backbone_loss@model.backbone_loss: circle
  - override /datamodule: backbone_pairs
  - override /model/loss: superglue
  - override /trainer: cpu
  - _self_

tags: [joint]
torch_threads: 1  # the second core builds the next batches' pyramids
init_weights: shipped
monitor: val/f1
trainer:
  max_epochs: 3
  check_val_every_n_epoch: 1
  limit_val_batches: 40
  log_every_n_steps: 10
datamodule:
  batch_size: 1
  num_workers: 1
model:
  _target_: dfgat.lit.joint_module.JointModule
  backbone:
    first_voxel_size: 0.5
  backbone_loss_weight: 1.0   # the backbone's own loss beside the matching loss (0 = matching loss only)
  backbone_lr: 1.0e-5         # a tenth of the matcher's: the backbone is already trained
  train_backbone: true
  freeze_backbone_norm: false # true: the backbone's batch-norm statistics stay the shipped ones
  num_keypoints: 256
  keypoint_radius: 1.5        # 3 voxels, as the shipped weights' extraction
  positive_radius: 0.75       # the backbone loss's correspondences: 1.5 voxels
  max_correspondences: 512
  matcher:
    width: 64
    gnn:
      heads: 4
      num_layers: 5
      num_keypoints: ${model.num_keypoints}
  optimizer:
    lr: 1.0e-4
  scheduler:
    milestones: [100]  # no step within the short run
