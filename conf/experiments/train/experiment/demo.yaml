# @package _global_
# A CPU-sized matcher on the keypoint cache of the synthetic data: width 64, 5 layers sampled from the
# chosen schedule's 9, 128 keypoints (the schedule's k scale with K). One step of 8 pairs takes about
# 0.55 s on one core, so 30 epochs of the ~130 standard train pairs take about 5-6 minutes on 2 cores.
#   dfgat-train experiment=demo
#   dfgat-train experiment=demo model/encoder=mdgat model/schedule=variant2 model/loss=superglue
defaults:
  - override /trainer: cpu
  - override /model/lr_schedule: step_demo  # the paper's step at epoch 20 of 30

tags: [matcher, demo]
torch_threads: 1  # the second core reads and pads the next batches
trainer:
  max_epochs: 30
  check_val_every_n_epoch: 3
  log_every_n_steps: 10
datamodule:
  batch_size: 8
  num_workers: 1
  num_keypoints: 128
model:
  matcher:
    width: 64
    gnn:
      heads: 4
      num_layers: 5
