# Pairs of your own drive (data=own, sequence 00 of its KITTI root), every sequence of the data in the
# one split `all`: every 3rd scan paired with one later scan it is predicted to overlap (from the
# poses), ICP-refined from the odometry's (or your poses file's) relative pose. A pair is dropped, and counted, when ICP fits badly, when it has to move the pose
# more than odometry can be off (drift, a failed ICP), or when the scans overlap too little.
#   dfgat-pairs data=own data.scans=DIR protocol=own_drive
name: own_drive
splits:
  all: ${data.sequences}
# partners by the overlap the poses predict (data.pairs.select_overlap_pairs), not by a fixed
# distance window: a 3-30 m window finds few partners on a short indoor drive (scans see 2-10 m) and
# turns a narrow-field sensor's partners out of its view
partner: overlap
partners_per_frame: 1
min_predicted_overlap: 0.3
max_predicted_overlap: 1.0
predicted_overlap_voxel_size: 0.5
# the distance band from the drive's own scale: 0.25-3 times its median point range (about 3-36 m
# on a street, 1-10 m indoors)
distance_band_of_median_range: [0.25, 3.0]
min_distance: 0.0
max_distance: null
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
