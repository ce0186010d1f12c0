# One short indoor walk of 200 scans (about 30 m at 0.15 m a scan, 10 Hz) through a storey of
# corridors, halls, rooms and flights of stairs along hall walls, scanned by a rosette sensor
# (conf/sensor/livox_avia.yaml: Livox Avia class, 70.4 x 77.2 degrees forward, 24,000 points a 0.1 s
# frame along petals that differ from frame to frame, 1.2 m up, carried): a sensor of another kind
# than the shipped weights' spinning ones, in a storey of its own (generator seed 12). The walk is
# slower than the other indoor drives (speed_scale 0.1 of street speeds, against 0.2) and passes a
# flight of stairs; it stays on the flat floor. The sensor is not part of this config: name it.
#   dfgat-synth data=synthetic_rosette_indoor sensor=livox_avia
defaults:
  - synthetic
  - _self_
name: synthetic_rosette_indoor
root: ${paths.data_dir}/synthetic_rosette_indoor
sequences: [0]
splits:  # one drive in every split (protocol=own_finetune cuts it by time)
  all: [0]
  train: [0]
  val: [0]
  test: [0]
generator:
  seed: 12
  frames_per_sequence: 200
  indoor_sequences: [0]
  indoor_scene:
    stairs_probability: 0.7
    speed_scale: 0.1
