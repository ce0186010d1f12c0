# dfgat-synth: write the synthetic KITTI-format dataset.
#   dfgat-synth                       # 11 sequences into data/synthetic (HDL-64E)
#   dfgat-synth data=synthetic_mini   # a small one
#   dfgat-synth sensor=mixed data.generator.motion_skew=true
defaults:
  - paths: default
  - hydra: default
  - data: synthetic
  - sensor: hdl64
  - _self_
task_name: synth
overwrite: false
birds_eye_png: true  # also write <root>/birds_eye_XX.png for the first sequence
