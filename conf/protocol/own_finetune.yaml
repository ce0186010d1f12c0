# Fine-tuning on your own drive (data=own, sequence 00), split by time so that nothing the evaluation
# reads was trained on: train on the first 65 % of the scans, validate on the next 10 %, test on the
# last 25 % (a pair keeps both its scans inside its split's share). Every scan starts up to three pairs
# with later scans it is predicted to overlap, near and far (or, with data.pairs, your pairs are used),
# ICP-refined and dropped by the same rules as protocol=own_drive.
#   dfgat-pairs data=own data.scans=DIR data.drive=lab protocol=own_finetune
#   dfgat-recipe recipe=finetune data.scans=DIR data.drive=lab   # the whole recipe: pairs, eval before, fine-tune, eval after
name: own_finetune
splits:  # every sequence of the data (your drive's one) in each split, cut by time_split
  train: ${data.sequences}
  val: ${data.sequences}
  test: ${data.sequences}
time_split:
  train: [0.0, 0.65]
  val: [0.65, 0.75]
  test: [0.75, 1.0]
# partners by the overlap the poses predict (data.pairs.select_overlap_pairs), not by a fixed
# distance window: a 3-30 m window finds few partners on a short indoor drive (scans see 2-10 m) and
# turns a narrow-field sensor's partners out of its view
partner: overlap
partners_per_frame: 3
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
frame_stride: 1
exclude: []
min_overlap: 0.2
min_matching_voxels: 0
overlap_voxel_size: 0.3
icp:  # as protocol=own_drive
  enabled: true
  max_correspondence_distance: 0.3
  max_iteration: 200
  voxel_size: 0.1
  method: point_to_plane
  min_fitness: 0.3
  max_correction_m: 0.5
  max_correction_deg: 2.0
seed: 0
