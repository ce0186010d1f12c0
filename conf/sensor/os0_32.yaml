# Ouster OS0-32: the 32-beam model of the OS0 (90-degree vertical field of view, short range): half
# the rings of os0_64, so twice the gap between rings; outside the shipped weights' training mix.
name: os0_32
blocks:
  - {top: 45.0, bottom: -45.0, count: 32}
azimuth_step_deg: 0.3515625
max_range: 50.0
min_range: 0.3
range_noise_std: 0.03
dropout: 0.02
mount_height: 1.73
