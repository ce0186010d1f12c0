# One short indoor walk of 200 scans (about 30 m at 0.15 m a scan, 10 Hz) through a storey of
# corridors, halls, rooms and flights of stairs along hall walls, scanned by a solid-state wide-field
# sensor (conf/sensor/solid_state_wide.yaml: a 192 x 144 grid over 120 x 90 degrees, forward-looking,
# 0.6 m up on a robot): a sensor of another kind than the shipped weights' spinning ones, in a storey
# of its own (generator seed 11). The walk is slower than the other indoor drives (speed_scale 0.1 of
# street speeds, against 0.2) and passes a flight of stairs; it stays on the flat floor.
# The sensor is not part of this config: name it.
#   dfgat-synth data=synthetic_solid_state_indoor sensor=solid_state_wide
defaults:
  - synthetic
  - _self_
name: synthetic_solid_state_indoor
root: ${paths.data_dir}/synthetic_solid_state_indoor
sequences: [0]
splits:  # one drive in every split (protocol=own_finetune cuts it by time)
  all: [0]
  train: [0]
  val: [0]
  test: [0]
generator:
  seed: 11
  frames_per_sequence: 200
  indoor_sequences: [0]
  indoor_scene:
    stairs_probability: 0.7
    speed_scale: 0.1
