# The demo's dataset: the same scenes and sensor, shorter drives (120 frames a sequence, about 85 m).
# `make demo` writes only the test sequences 08-10; `make demo-train` adds the others.
#   dfgat-synth data=synthetic_demo
defaults:
  - synthetic
  - _self_
name: synthetic_demo
root: ${paths.data_dir}/synthetic_demo
generator:
  frames_per_sequence: 120
