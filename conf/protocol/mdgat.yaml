# MDGAT's released code: one random partner per frame within 0-11 m, raw poses (no ICP). Its own split
# of KITTI's 11 sequences is part of its protocol, so it replaces the data's splits.
defaults:
  - standard
  - _self_
name: mdgat
splits:
  train: [0, 2, 3, 4, 5, 6, 7]
  val: [9]
  test: [10]
partner: random_within
min_distance: 0.0
max_distance: 11.0
hop: false
exclude: []
icp:
  enabled: false
