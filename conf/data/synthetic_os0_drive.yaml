# One 240-scan street drive scanned by an Ouster OS0-64 (90-degree vertical field of view), a sensor
# outside the shipped weights' training mix, in a town of its own (generator seed 7): the "new sensor"
# of the fine-tuning guide (docs/own_sensor.md). Its scans are imported like
# a user's folder (data=own), so the fine-tune never reads its true poses.
#   dfgat-synth data=synthetic_os0_drive sensor=os0_64
defaults:
  - synthetic
  - _self_
name: synthetic_os0_drive
root: ${paths.data_dir}/synthetic_os0_drive
sequences: [0]
splits:  # one drive in every split (protocol=own_finetune cuts it by time)
  all: [0]
  train: [0]
  val: [0]
  test: [0]
generator:
  seed: 7
  frames_per_sequence: 240
