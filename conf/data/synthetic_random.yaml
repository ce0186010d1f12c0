# The embedded dataset with domain randomisation: a sensor per sequence from the mixed presets, its
# mounting, beams, field of view, resolution, noise, ray drop and range drawn per sequence
# (conf/sensor/randomized.yaml). 22 drives: 00-15 train, 16-18 val, 19-21 test.
#   dfgat-synth data=synthetic_random sensor=randomized
#   dfgat-pairs data=synthetic_random protocol=transfer
defaults:
  - synthetic
  - _self_
name: synthetic_random
root: ${paths.data_dir}/synthetic_random
sequences: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21]
splits:
  train: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15]
  val: [16, 17, 18]
  test: [19, 20, 21]
