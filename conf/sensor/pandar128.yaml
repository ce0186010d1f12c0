# A 128-beam automotive LiDAR (Hesai Pandar128 class): 0.125-degree beams around the horizon, where
# distant cars and pedestrians are, sparser above and below.
name: pandar128
blocks:
  - {top: 15.0, bottom: 3.0, count: 13}     # 1 degree apart
  - {top: 2.0, bottom: -6.0, count: 64}     # 0.127 degrees apart
  - {top: -6.37, bottom: -25.0, count: 51}  # 0.37 degrees apart
azimuth_step_deg: 0.2
max_range: 200.0
min_range: 0.5
range_noise_std: 0.02
dropout: 0.02
mount_height: 1.73
