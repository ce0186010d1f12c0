# One slow street drive of 230 scans (about 90 m, 0.4 m a scan at 10 Hz: a robot's or a cyclist's
# pace, speed_scale 0.3 of the car speeds) through a town of its own (generator seed 13), scanned by
# a rosette sensor (conf/sensor/livox_avia.yaml: Livox Avia class, 70.4 x 77.2 degrees forward,
# 24,000 points a 0.1 s frame, 1.2 m up): forward-looking, so a turn loses most of the overlap.
# The sensor is not part of this config: name it.
#   dfgat-synth data=synthetic_rosette_drive sensor=livox_avia
defaults:
  - synthetic
  - _self_
name: synthetic_rosette_drive
root: ${paths.data_dir}/synthetic_rosette_drive
sequences: [0]
splits:  # one drive in every split (protocol=own_finetune cuts it by time)
  all: [0]
  train: [0]
  val: [0]
  test: [0]
generator:
  seed: 13
  frames_per_sequence: 230
  scene:
    speed_scale: 0.3
