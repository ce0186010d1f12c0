# @package _global_
# Train and validate on the same few batches: the loss must fall.
defaults:
  - default
trainer:
  max_epochs: 30
  overfit_batches: 2
