# Pairs of your own drive (data=own, sequence 00 of its KITTI root), every sequence of the data in the
# one split `all`: one random
# partner 3-30 m ahead of every 3rd scan, ICP-refined from the odometry's (or your poses file's)
# relative pose. A pair is dropped, and counted, when ICP fits badly, when it has to move the pose
# more than odometry can be off (drift, a failed ICP), or when the scans overlap too little.
#   dfgat-pairs data=own data.scans=DIR protocol=own_drive
name: own_drive
splits:
  all: ${data.sequences}
partner: random_within
min_distance: 3.0
max_distance: 30.0
lookahead: 100
hop: false
frame_stride: 3
exclude: []
min_overlap: 0.2
min_matching_voxels: 0
overlap_voxel_size: 0.3
icp:
  enabled: true
  max_correspondence_distance: 0.3
  max_iteration: 200
  voxel_size: 0.1
  method: point_to_plane
  min_fitness: 0.3
  max_correction_m: 0.5
  max_correction_deg: 2.0
seed: 0
