# The campaign's pairs (recipe=campaign, data=synthetic_campaign): the overlap partner of
# protocol=own_finetune on every sequence of the data's splits. Every second frame starts up to two
# pairs with later frames it is predicted to overlap (a shared-voxel share of 0.3 or more), one near
# and one far, within 0.25-3 times the drive's own median point range: a street's 3-36 m and a
# storey's 1-10 m alike, and a narrow-field sensor's partners along its view. The synthetic poses
# are exact, so no ICP (it would only add its own error).
#   dfgat-pairs data=synthetic_campaign protocol=campaign
defaults:
  - standard
  - _self_
name: campaign
partner: overlap
partners_per_frame: 2
min_predicted_overlap: 0.3
max_predicted_overlap: 1.0
predicted_overlap_voxel_size: 0.5
distance_band_of_median_range: [0.25, 3.0]
min_distance: 0.0
max_distance: null
lookahead: 100
hop: false
frame_stride: 2
exclude: []
min_overlap: 0.2
icp:
  enabled: false
