# @package model.matcher.encoder
# DFGAT's encoder (eq. 2 and 4): D3Feat descriptor through MLP_desc, combined with the keypoint
# encoding MLP_pos([x, y, z, score]). combine: sum (default, MDGAT's) | concat.
_target_: dfgat.models.encoders.DescriptorEncoder
width: ${model.matcher.width}
descriptor_dim: ${cache_features.descriptor_dim}
hidden: [64, 128]
combine: sum
keypoint_hidden: [32, 64, 128]
xyz_scale: 50.0  # metres: xyz / 50 is of order one for KITTI keypoints
