# @package _global_
# Fine-tune the shipped matcher (or `init_weights=<bundle or dfgat-train checkpoint>`) on the keypoint
# cache of your own drive, extracted by the fine-tuned backbone (cache_name=finetune): the shipped
# architecture (width 64, 5 layers, 256 keypoints, SuperGlue loss), a tenth of the learning rate.
# About 3 minutes on 2 CPU cores for ~150 train pairs. dfgat-recipe recipe=finetune runs it with the other stages.
#   dfgat-train experiment=finetune data.drive=lab
defaults:
  - demo
  - override /data: own
  - override /protocol: own_finetune
  - override /model/loss: superglue
  - _self_

tags: [matcher, finetune]
init_weights: shipped
cache_name: finetune
trainer:
  max_epochs: 8
  check_val_every_n_epoch: 1
datamodule:
  num_keypoints: 256
model:
  optimizer:
    lr: 1.0e-4
  scheduler:
    milestones: [100]  # no step within the short run
