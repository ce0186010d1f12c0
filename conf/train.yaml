# dfgat-train: the DFGAT matcher, trained on the keypoint cache that `dfgat-extract` wrote.
#   dfgat-train experiment=demo                                        # CPU-sized, synthetic data
#   dfgat-train experiment=paper data=kitti data.root=/data/kitti protocol=dfgat
#   dfgat-train model/encoder=mdgat model/schedule=variant2 model/loss=superglue
#   dfgat-train ckpt_path=logs/train/runs/<run>/checkpoints/last.ckpt   # resume
defaults:
  - _self_
  - paths: default
  - hydra: default
  - data: synthetic
  - protocol: standard
  - ground_truth: mutual  # mutual | mdgat: how keypoint matches are labelled
  - datamodule: keypoints
  - model: matcher   # with model/encoder, model/schedule, model/loss
  - trainer: cpu
  - logger: csv
  - callbacks: default
  - debug: null
  - experiment: null

task_name: train
tags: [matcher]
seed: 0
torch_threads: null  # threads for the network's CPU maths; null = torch's default
train: true
test: true
ckpt_path: null
init_weights: null  # fine-tuning: a weights bundle (`shipped` = the shipped one) or a checkpoint whose network starts the run
monitor: val/f1
optimized_metric: val/f1_best
cache_dir: ${paths.data_dir}/cache/${data.name}/${protocol.name}/${cache_name}
cache_name: default
# widths of what the cache holds, set by the backbone that extracted it (checked when training
# starts): descriptor_dim = the backbone's descriptor_dim; global_dim = base_channels * 2^(num_levels-1),
# 512 for model/backbone=backbone_mini, 2048 for backbone_kitti
cache_features:
  descriptor_dim: 32
  global_dim: 512

# this command's experiments only (conf/experiments/train/experiment/): another command's experiment
# is refused when the config is composed, with this command's choices listed
hydra:
  searchpath:
    - pkg://dfgat.conf.experiments.train
