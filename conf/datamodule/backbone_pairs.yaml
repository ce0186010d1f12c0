# Pairs for the backbone: voxelised at the backbone's first voxel, with its KPConv pyramid built in
# the loader workers.
defaults:
  - pairs
  - _self_
voxel_size: ${model.backbone.first_voxel_size}
pyramid:
  first_voxel_size: ${model.backbone.first_voxel_size}
  num_levels: ${model.backbone.num_levels}
  radius_factor: ${model.backbone.radius_factor}
  max_neighbors: ${model.backbone.max_neighbors}
