# @package model.matcher.encoder
# A small PointNet over each keypoint's patch of raw neighbours (offsets / patch_scale metres):
# shared point MLP, max over the patch, MLP, combined with the keypoint encoding.
_target_: dfgat.models.encoders.PatchPointNetEncoder
width: ${model.matcher.width}
point_hidden: [32, 64, 128]
hidden: [128]
combine: sum
keypoint_hidden: [32, 64, 128]
xyz_scale: 50.0
patch_scale: 1.0
