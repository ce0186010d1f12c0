# Velodyne HDL-64E as KITTI mounts it. The azimuth step follows what a real
# KITTI 10 Hz scan shows (about 2,000 returns per laser per turn, about 124k points), not the
# 0.08-0.09 degree figure also quoted for the sensor.
name: hdl64
blocks:
  - {top: 2.0, bottom: -8.33, count: 32}    # upper block, about 1/3 degree apart
  - {top: -8.87, bottom: -24.9, count: 32}  # lower block, about 1/2 degree apart
azimuth_step_deg: 0.176
max_range: 120.0
min_range: 2.0
range_noise_std: 0.02
dropout: 0.02
mount_height: 1.73
