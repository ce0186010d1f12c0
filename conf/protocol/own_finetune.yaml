# Fine-tuning on your own drive (data=own, sequence 00), split by time so that nothing the evaluation
# reads was trained on: train on the first 65 % of the scans, validate on the next 10 %, test on the
# last 25 % (a pair keeps both its scans inside its split's share). Every scan starts a pair with one
# random partner 3-30 m ahead (or, with data.pairs, your pairs are used), ICP-refined and dropped by the
# same rules as protocol=own_drive.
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
partner: random_within
min_distance: 3.0
max_distance: 30.0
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
