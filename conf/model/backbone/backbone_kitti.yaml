# D3Feat's KITTI size: 5 levels from a 0.30 m first voxel, 128 channels at level 0 doubling per level
# (2048 at the coarsest), 15 kernel points, radius 2.5 and sigma 1.2 voxels, 32-d descriptors.
_target_: dfgat.models.backbone.KPConvBackbone
in_channels: 1
base_channels: 128
num_levels: 5
descriptor_dim: 32
first_voxel_size: 0.3
radius_factor: 2.5
sigma_factor: 1.2
kernel_size: 15
blocks_per_level: 2
# neighbour lists per level, nearest first (KPConv's "neighborhood limits"): about the 80th
# percentile of the neighbour counts of 0.3 m voxelised street scenes, so few lists are cut short
max_neighbors: [32, 40, 40, 40, 40]
bn_momentum: 0.1
