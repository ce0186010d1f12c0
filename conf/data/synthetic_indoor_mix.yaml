# The candidate training mix (dfgat-recipe recipe=transfer mix=indoor; the shipped weights use mix=mixed): 22 street drives with domain
# randomisation (as data=synthetic_random) and 8 indoor storeys (corridors, halls, rooms under a
# ceiling: dfgat.data.synthetic.indoor), a sensor drawn per sequence. Street drives 00-15 and indoor
# storeys 22-27 train, 16-18 and 28 validate, 19-21 and 29 test.
#   dfgat-synth data=synthetic_indoor_mix sensor=randomized_indoor
#   dfgat-pairs data=synthetic_indoor_mix protocol=transfer
defaults:
  - synthetic
  - _self_
name: synthetic_indoor_mix
root: ${paths.data_dir}/synthetic_indoor_mix
sequences: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21,
            22, 23, 24, 25, 26, 27, 28, 29]
splits:
  train: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 22, 23, 24, 25, 26, 27]
  val: [16, 17, 18, 28]
  test: [19, 20, 21, 29]
generator:
  indoor_sequences: [22, 23, 24, 25, 26, 27, 28, 29]
  indoor_scene: {}  # keyword arguments of dfgat.data.synthetic.indoor.build_indoor_scene
