# @package model.matcher.encoder
# MDGAT's encoder: 33-d FPFH (normals oriented towards the sensor, divided by its sum) through an
# MLP, combined with the keypoint encoding.
_target_: dfgat.models.encoders.FPFHEncoder
width: ${model.matcher.width}
hidden: [64, 128]
combine: sum
keypoint_hidden: [32, 64, 128]
xyz_scale: 50.0
