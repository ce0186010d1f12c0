# Many more training pairs than `standard`, over the baselines real use meets: one random partner per
# frame (every 3rd frame) 3-30 m ahead, ICP-refined. Validation and test keep `standard`'s drives.
#   dfgat-pairs data=synthetic_mixed protocol=transfer 'splits=[train,val]'
defaults:
  - standard
  - _self_
name: transfer
partner: random_within
min_distance: 3.0
max_distance: 30.0
lookahead: 100
hop: false
frame_stride: 3
exclude: []
min_overlap: 0.1
