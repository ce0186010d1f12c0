# The embedded dataset scanned by a different sensor per sequence (HDL-64E, HDL-32E, VLP-16, OS1-64,
# Pandar128 class): what the shipped weights are trained on, since users bring scans of many sensors.
#   dfgat-synth data=synthetic_mixed sensor=mixed
defaults:
  - synthetic
  - _self_
name: synthetic_mixed
root: ${paths.data_dir}/synthetic_mixed
