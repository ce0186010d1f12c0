# @package _global_
# An ablation sweep with 3 seeds, Table 6 (losses) by default: the synthetic data and its standard
# pairs, the shipped backbone's keypoint cache (cache_name=shipped), then the sweep's settings x seeds
# 0,1,2 (one job after the other; `sweep_overrides` adds to them) and dfgat-report, whose seeds table
# gives mean +/- std per setting and marks differences beyond 2 std. About 70 minutes on 2 CPU cores
# for the loss sweep (6-7 minutes a job). A killed sweep starts again from its first job; the data and
# the cache are reused.
#   dfgat-recipe recipe=ablation [sweep=ablation_loss | ablation_gat | ablation_encoder]
#   dfgat-recipe recipe=ablation "sweep_overrides=[model/loss=gap_balanced]"
name: ablation
sweep: ablation_loss
seeds: 0,1,2
sweep_overrides: []
runs: logs/${sweep}
shared: logs/ablation_data      # the data and cache every sweep reuses (the steps marked shared)
steps:
  synth:
    shared: true
    title: synthesise the drives (data=synthetic)
    stage: synthesise
    overrides: [data=synthetic]
  pairs:
    shared: true
    title: "pairs: standard"
    stage: pairs
    overrides: [data=synthetic]
  extract:
    shared: true
    title: keypoint cache of the shipped backbone (cache_name=shipped)
    stage: extract
    overrides: [data=synthetic, ckpt_path=src/dfgat/weights/dfgat_synthetic.pt, cache_name=shipped,
                settings.keypoint_radius=1.5, "headings={train:2,val:1,test:1}", "torch_threads=${torch_threads}"]
  sweep:
    title: "${sweep} x seeds ${seeds}"
    stage: train_matcher
    multirun: true
    overrides: ${concat:['experiment=${sweep}','data=synthetic','cache_name=shipped','seed=${seeds}'],${sweep_overrides}}
  report:
    title: the sweep's tables (seeds table included)
    stage: report
    of: ${runs}/sweep
done_message: "report: ${runs}/sweep/report/report.md"
