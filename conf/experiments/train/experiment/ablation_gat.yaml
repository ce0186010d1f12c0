# @package _global_
# Table 5: the dynamic graph attention network with each top-k decay schedule (dfgat, variant1,
# variant2), all at the CPU-sized `demo` settings (width 64, 5 of the schedule's 9
# layers, 128 keypoints: the schedules' k scale with K). One job per schedule, one after the other;
# each fits, then tests its best checkpoint (test/f1 in <sweep dir>/<job>/csv/version_0/metrics.csv).
#   dfgat-train -m experiment=ablation_gat                                         # sequential
#   dfgat-train -m experiment=ablation_gat hydra/launcher=joblib hydra.launcher.n_jobs=3
#   dfgat-train -m experiment=ablation_gat model/schedule=dfgat,variant1,variant2,full   # with full attention
defaults:
  - demo
  - _self_

tags: [matcher, ablation, gat]
hydra:
  sweep:
    subdir: ${hydra.job.num}_${hydra:runtime.choices.model/schedule}
  sweeper:
    params:
      model/schedule: dfgat,variant1,variant2
