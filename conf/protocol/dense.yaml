# A dense train protocol for the matcher: every frame with two random partners, one within
# 0-11 m (MDGAT's rule) and one 5-30 m away (the baselines real use meets), on standard's splits; about
# 3,400 train pairs on the synthetic drives instead of standard's 134. The synthetic poses are exact,
# so no ICP; real data with raw poses: icp.enabled=true.
#   dfgat-pairs data=synthetic protocol=dense 'splits=[train,val]'
defaults:
  - standard
  - _self_
name: dense
partner: random_within
min_distance: 0.0
max_distance: 11.0
extra_bands: [[5.0, 30.0]]
lookahead: 100
hop: false
frame_stride: 1
exclude: []
min_overlap: 0.1
icp:
  enabled: false
