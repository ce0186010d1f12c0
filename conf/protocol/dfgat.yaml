# The DFGAT paper: pairs at least 10 m apart with more than 30 % overlap; a pair is dropped when ICP
# fails or fewer than 1000 voxels match. The paper's own split of KITTI's 11 sequences is part of its
# protocol, so it replaces the data's splits.
defaults:
  - standard
  - _self_
name: dfgat
splits:
  train: [0, 1, 2, 3, 4, 5, 6, 7, 9]
  val: [8]
  test: [10]
partner: first_beyond
hop: false
frame_stride: 1
exclude: []
min_overlap: 0.3
min_matching_voxels: 1000
icp:
  min_fitness: 0.3
