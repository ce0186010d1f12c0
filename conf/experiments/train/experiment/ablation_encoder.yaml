# @package _global_
# Table 4: the matcher with each keypoint encoder: PointNet over raw patches, D3Feat descriptor plus the
# global feature, MDGAT's FPFH, and DFGAT's D3Feat descriptor; all at the CPU-sized `demo` settings
# (width 64, 5 layers, 128 keypoints). One job per encoder, one after the other; each fits, then tests
# its best checkpoint (test/f1 in <sweep dir>/<job>/csv/version_0/metrics.csv).
#   dfgat-train -m experiment=ablation_encoder                                     # sequential
#   dfgat-train -m experiment=ablation_encoder hydra/launcher=joblib hydra.launcher.n_jobs=2
#   dfgat-train -m experiment=ablation_encoder hydra/launcher=slurm trainer=gpu hydra.launcher.partition=gpu
# `global` reads the cache's global feature: cache_features.global_dim must be the extracting backbone's.
defaults:
  - demo
  - _self_

tags: [matcher, ablation, encoder]
hydra:
  sweep:
    subdir: ${hydra.job.num}_${hydra:runtime.choices.model/encoder}
  sweeper:
    params:
      model/encoder: pointnet,global,mdgat,dfgat
