# @package _global_
# Table 6: the matcher trained with each loss (gap, the gap loss with matched and dustbin rows
# balanced, SuperGlue NLL, hardest-negative triplet), all at the CPU-sized `demo` settings (width 64,
# 5 layers, 128 keypoints). One job per loss, run one after the other; each fits, then tests its best
# checkpoint (test/f1 in <sweep dir>/<job>/csv/version_0/metrics.csv). A job is the demo's 30 epochs,
# about 5-6 minutes on a 2-core CPU: 20-25 minutes in all.
#   dfgat-train -m experiment=ablation_loss                                        # sequential
#   dfgat-train -m experiment=ablation_loss hydra/launcher=joblib hydra.launcher.n_jobs=3
#   dfgat-train -m experiment=ablation_loss hydra/launcher=slurm trainer=gpu hydra.launcher.partition=gpu
#   dfgat-train -m experiment=ablation_loss model/loss=gap,triplet                 # a subset
defaults:
  - demo
  - _self_

tags: [matcher, ablation, loss]
hydra:
  sweep:
    subdir: ${hydra.job.num}_${hydra:runtime.choices.model/loss}
  sweeper:
    params:
      model/loss: gap,gap_balanced,superglue,triplet
