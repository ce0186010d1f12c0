# @package _global_
defaults:
  - default
trainer:
  max_epochs: 1
  profiler: simple
  limit_train_batches: 10
  limit_val_batches: 2
