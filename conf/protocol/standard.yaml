# FCGF / D3Feat / Predator / GeoTransformer: for each frame, the last frame before the first one more
# than 10 m away within the next 100 frames, hopping past the partner; ICP-refined ground truth.
name: standard
splits:  # the data's own (conf/data): which sequences train, validate and test
  train: ${data.splits.train}
  val: ${data.splits.val}
  test: ${data.splits.test}
partner: last_within
min_distance: 10.0
max_distance: null
lookahead: 100
hop: true
frame_stride: 1
exclude: [[8, 15, 58]]  # (sequence, ref_frame, src_frame): a known bad pair of real KITTI
min_overlap: 0.0
min_matching_voxels: 0
overlap_voxel_size: 0.3
icp:
  enabled: true
  max_correspondence_distance: 0.2
  max_iteration: 200
  voxel_size: 0.05
  method: point_to_point
  min_fitness: 0.0
seed: 0
