# @package _global_
# The backbone of the shipped weights: `backbone_mini` on a coarser first voxel (0.5 m instead of
# 0.3 m), whose features transfer from the synthetic scans to real scans of other sensors far better
# (dense-match RANSAC on the real dev drives 67 % -> 80 % after 10 minutes of
# training), trained on the many 3-30 m pairs of `protocol=transfer`. Radii scale with the voxel.
#   dfgat-train-backbone experiment=backbone_transfer data=synthetic_mixed protocol=transfer
defaults:
  - backbone_mini
  - _self_

tags: [backbone, transfer]
model:
  backbone:
    first_voxel_size: 0.5
  positive_radius: 0.75   # 1.5 voxels
  keypoint_radius: 1.5    # 3 voxels
  ransac_distance: 1.0
trainer:
  max_epochs: 100
  check_val_every_n_epoch: 1
  limit_val_batches: 40   # 40 of the val pairs: validation stays a small part of an epoch
callbacks:
  # the shared real dev drives registered at every validation (5 pairs a drive, random headings):
  # real/success, real/repeatability and real/inlier_ratio in the training log beside the synthetic
  # val/ figures; the checkpoint is still chosen on the synthetic val split (monitor), so the dev
  # drives stay a yardstick, not training data. Skipped with a warning where ../shared is absent.
  real_pairs:
    _target_: dfgat.lit.callbacks.RealPairsValidation
    root: ${paths.root_dir}/../shared/data/real/dev
    every_n_epochs: 1
    max_pairs_per_set: 5
    keypoint_radius: ${model.keypoint_radius}
    ransac_distance: ${model.ransac_distance}
