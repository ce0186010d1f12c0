# A small D3Feat-style backbone that trains from scratch on a 2-core CPU (tests, quick runs).
_target_: dfgat.models.backbone.KPConvBackbone
in_channels: 1
base_channels: 32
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
