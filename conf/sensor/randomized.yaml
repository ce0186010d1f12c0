# Domain randomisation: one of the mixed presets per sequence, then every knob drawn per sequence
# (dfgat.data.synthetic.sensors.RANDOMIZE_KNOBS): so a backbone sees more than five fixed sensors.
#   dfgat-synth data=synthetic_random sensor=randomized
defaults:
  - mixed
  - _self_
name: randomized
randomize:
  mount_height: [1.2, 2.4]
  tilt_deg: 4.0
  beam_stride: [1, 1, 2]
  fov_scale: [0.8, 1.3]
  azimuth_step_scale: [0.6, 1.6]
  range_noise_std: [0.01, 0.04]
  dropout: [0.0, 0.15]
  max_range: [60.0, 150.0]
