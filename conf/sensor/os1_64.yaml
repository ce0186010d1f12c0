# Ouster OS1-64 in its 1024 x 10 Hz mode: 64 beams spread evenly over 45 degrees.
name: os1_64
blocks:
  - {top: 22.5, bottom: -22.5, count: 64}
azimuth_step_deg: 0.3515625
max_range: 120.0
min_range: 0.8
range_noise_std: 0.03
dropout: 0.02
mount_height: 1.73
