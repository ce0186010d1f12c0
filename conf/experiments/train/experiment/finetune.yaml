# @package _global_
# Fine-tune the shipped matcher (or `init_weights=<bundle or dfgat-train checkpoint>`) on the keypoint
# cache of your own drive, extracted by the fine-tuned backbone (cache_name=finetune): the shipped
# architecture (width 64, 5 layers, 256 keypoints) and the loss it was trained with (the balanced gap
# loss, recipe=matcher: another loss under it makes it relearn its dustbin, and on a short drive it
# learnt to abstain), a tenth of the learning rate, the best epoch by val registration success.
# About 3 minutes on 2 CPU cores for ~150 train pairs. dfgat-recipe recipe=finetune runs it with the other stages.
#   dfgat-train experiment=finetune data.drive=lab
defaults:
  - demo
  - override /data: own
  - override /protocol: own_finetune
  - override /model/loss: gap_balanced
  - _self_

tags: [matcher, finetune]
init_weights: shipped
cache_name: finetune
monitor: val/selection  # val registration success from the matcher's candidates (a collapsed matcher cannot win it), ties broken by F1
trainer:
  max_epochs: 12
  check_val_every_n_epoch: 1
datamodule:
  num_keypoints: 256
model:
  optimizer:
    lr: 1.0e-4
  scheduler:
    milestones: [100]  # no step within the short run
