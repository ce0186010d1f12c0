# Ouster OS0-64: 64 beams over a 90-degree vertical field of view, short range; the sensor class of
# indoor and handheld mapping (the shared balm_os0_indoor drive).
name: os0_64
blocks:
  - {top: 45.0, bottom: -45.0, count: 64}
azimuth_step_deg: 0.3515625
max_range: 50.0
min_range: 0.3
range_noise_std: 0.03
dropout: 0.02
mount_height: 1.73
