# Velodyne VLP-16 (Puck): 16 lasers 2 degrees apart.
name: vlp16
blocks:
  - {top: 15.0, bottom: -15.0, count: 16}
azimuth_step_deg: 0.2
max_range: 100.0
min_range: 0.9
range_noise_std: 0.03
dropout: 0.02
mount_height: 1.73
