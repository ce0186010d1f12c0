# dfgat-test-matcher: Table 1's matching metrics (precision, accuracy, recall, F1) of a trained matcher.
#   dfgat-test-matcher ckpt_path=logs/train/runs/<run>/checkpoints/epoch_019.ckpt experiment=demo
#   dfgat-test-matcher ckpt_path=... datamodule.eval_src_heading=1   # every source turned (robustness)
#   dfgat-test-matcher ckpt_path=... datamodule.splits.test=val     # another pair-list split
# The model is built from the same configs as dfgat-train: pass the experiment and model overrides
# the checkpoint was trained with (a mismatch is reported by name).
defaults:
  - _self_
  - paths: default
  - hydra: default
  - data: synthetic
  - protocol: standard
  - ground_truth: mutual  # mutual | mdgat: how keypoint matches are labelled
  - datamodule: keypoints
  - model: matcher
  - trainer: cpu
  - logger: csv
  - callbacks: default
  - debug: null
  - experiment: null

task_name: test_matcher
tags: [matcher, test]
seed: 0
torch_threads: null
ckpt_path: ???
monitor: val/f1  # the checkpoint callback of the training run, so its state matches
cache_dir: ${paths.data_dir}/cache/${data.name}/${protocol.name}/${cache_name}
cache_name: default
cache_features:  # see train.yaml
  descriptor_dim: 32
  global_dim: 512

# this command's experiments only (conf/experiments/train/experiment/): another command's experiment
# is refused when the config is composed, with this command's choices listed
hydra:
  searchpath:
    - pkg://dfgat.conf.experiments.train
