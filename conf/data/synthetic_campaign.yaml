# The campaign's training data (recipe=campaign): 18 street drives and 12 indoor storeys (corridors,
# halls, rooms, flights of stairs) scanned by the campaign's sensors (conf/sensor/campaign.yaml: the
# spinning presets, the rosette and the solid-state grid, randomised per sequence), 240 scans each.
# Streets 00-13 and storeys 18-25 train, 14-15 and 26-27 validate, 16-17 and 28-29 test. Generator
# seed 21: scenes of their own, none of the new-sensor drives (seeds 11-13) nor the shipped weights'.
#   dfgat-synth data=synthetic_campaign sensor=campaign
#   dfgat-pairs data=synthetic_campaign protocol=campaign
defaults:
  - synthetic
  - _self_
name: synthetic_campaign
root: ${paths.data_dir}/synthetic_campaign
sequences: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17,
            18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 28, 29]
splits:
  train: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 18, 19, 20, 21, 22, 23, 24, 25]
  val: [14, 15, 26, 27]
  test: [16, 17, 28, 29]
generator:
  seed: 21
  frames_per_sequence: 240
  indoor_sequences: [18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 28, 29]
  indoor_scene:
    stairs_probability: 0.5
    speed_scale: 0.15
