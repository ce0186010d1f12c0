# One 240-scan walk through an indoor storey (corridors, halls, rooms under a ceiling) scanned by an
# Ouster OS0-64: a sensor and a kind of place outside the shipped weights' training mix (street drives
# of five other sensors), built with a seed of its own. The "new sensor" of the fine-tuning guide
# (docs/own_sensor.md): its scans are imported like a user's folder
# (data=own, KISS-ICP odometry), so the fine-tune never reads its true poses; those poses check the
# evaluation (bench/own_pairs_vs_truth.py, protocol own_finetune on this root).
#   dfgat-synth data=synthetic_os0_indoor sensor=os0_64
defaults:
  - synthetic
  - _self_
name: synthetic_os0_indoor
root: ${paths.data_dir}/synthetic_os0_indoor
sequences: [0]
splits:  # one drive in every split (protocol=own_finetune cuts it by time)
  all: [0]
  train: [0]
  val: [0]
  test: [0]
generator:
  seed: 7
  frames_per_sequence: 240
  indoor_sequences: [0]
