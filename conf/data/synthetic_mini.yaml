# A small synthetic dataset for tests and quick looks: same layout and sequences, short drives.
defaults:
  - synthetic
  - _self_
name: synthetic_mini
root: ${paths.data_dir}/synthetic_mini
generator:
  frames_per_sequence: 24
  scene:
    extent_m: 200.0
