# A 240-scan walk through another indoor storey (seed 11), for fine-tuning with a sparser sensor than
# os0_64: dfgat-synth data=synthetic_os0_32_indoor sensor=os0_32 (docs/benchmarks.md, fine-tuning).
defaults:
  - synthetic
  - _self_
name: synthetic_os0_32_indoor
root: ${paths.data_dir}/synthetic_os0_32_indoor
sequences: [0]
splits:  # one drive in every split (protocol=own_finetune cuts it by time)
  all: [0]
  train: [0]
  val: [0]
  test: [0]
generator:
  seed: 11
  frames_per_sequence: 240
  indoor_sequences: [0]
