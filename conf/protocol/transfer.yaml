# Many more training pairs than `standard`, over the baselines real use meets: one random partner per
# frame (every 3rd frame) 3-30 m ahead, ICP-refined. The splits are the data's (conf/data).
#   dfgat-pairs data=synthetic_mixed protocol=transfer 'splits=[train,val]'
#   dfgat-pairs data=synthetic_random protocol=transfer        # 22 drives: 00-15 train, 16-18 val, 19-21 test
#   dfgat-pairs data=synthetic_indoor_mix protocol=transfer    # 30 drives, street and indoor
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
icp:
  # the synthetic generator's poses are exact; ICP refinement (4-6 s a pair at 30 m on 2 cores) would
  # only add its own error. Real data with raw poses: dfgat-pairs protocol=transfer icp.enabled=true
  enabled: false
