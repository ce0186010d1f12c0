# Velodyne HDL-32E: 32 lasers 1.33 degrees apart.
name: hdl32
blocks:
  - {top: 10.67, bottom: -30.67, count: 32}
azimuth_step_deg: 0.16
max_range: 100.0
min_range: 1.0
range_noise_std: 0.02
dropout: 0.02
mount_height: 1.73
