# @package _global_
# Table 1: one trained matcher checkpoint tested with each match rule: the plain mutual argmax
# (threshold 0.0, MDGAT's) and SuperGlue's confidence threshold exp(Z_ij) > t for t = 0.1, 0.2, 0.3.
# No training: each job only tests ckpt_path (test/* in <sweep dir>/<job>/csv/version_0/metrics.csv).
#   dfgat-train -m experiment=matcher_comparison ckpt_path=logs/train/runs/<run>/checkpoints/epoch_029.ckpt
# Always with -m: a single run (no sweeper) does not get the ckpt_path check below.
# The model is built from the `demo` configs: add the model overrides the checkpoint was trained with
# (e.g. model/encoder=mdgat), or `experiment=paper`-sized settings for a paper-sized checkpoint.
defaults:
  - demo
  - _self_

tags: [matcher, comparison, threshold]
train: false
hydra:
  sweep:
    subdir: ${hydra.job.num}_threshold_${model.match_threshold}
  sweeper:
    params:
      model.match_threshold: 0.0,0.1,0.2,0.3
      # ckpt_path is required, but `ckpt_path: ???` here could not replace train.yaml's null (OmegaConf
      # merges skip missing values): each job gets it as an override instead, so a missing one reaches
      # the first job as the string 'None' and is refused there as no such checkpoint
      ckpt_path: "'${ckpt_path}'"
