# @package _global_
# fast_dev_run: one train, val and test batch, to check the wiring.
defaults:
  - default
trainer:
  fast_dev_run: true
