# @package model.matcher.encoder
# "Global Desc.": the dfgat encoder with the backbone's max-pooled global feature (L2-normalised)
# joined to every keypoint's descriptor at the input of MLP_desc.
_target_: dfgat.models.encoders.GlobalDescriptorEncoder
width: ${model.matcher.width}
descriptor_dim: ${cache_features.descriptor_dim}
global_dim: ${cache_features.global_dim}
hidden: [64, 128]
combine: sum
keypoint_hidden: [32, 64, 128]
xyz_scale: 50.0
