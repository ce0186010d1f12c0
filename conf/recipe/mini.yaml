# @package _global_
# The whole chain in minutes (a check of an install, a GPU machine, or a change): synthetic_mini's
# drives and pairs, a small backbone and the demo matcher trained for a few batches (debug=limit),
# their keypoint cache, a bundle, dfgat-eval on a few test pairs and a report. The figures mean nothing.
#   dfgat-recipe recipe=mini [trainer=gpu]
name: mini
runs: logs/mini
eval_pairs: 4
steps:
  synth:
    stage: synthesise
    overrides: [data=synthetic_mini, birds_eye_png=false]
  pairs:
    stage: pairs
    overrides: [data=synthetic_mini, "splits=[train,val,test]"]
  backbone:
    stage: train_backbone
    overrides: [experiment=backbone_mini, data=synthetic_mini, debug=limit, trainer.max_epochs=1, test=false]
  extract:
    stage: extract
    overrides: [data=synthetic_mini, "splits=[train,val]", cache_name=mini, "headings={train:2,val:1,test:1}",
                settings.num_keypoints=64, "torch_threads=${torch_threads}"]
    checkpoints: {ckpt_path: backbone/last}
  matcher:
    stage: train_matcher
    overrides: [experiment=demo, data=synthetic_mini, cache_name=mini, datamodule.num_keypoints=64,
                debug=limit, trainer.max_epochs=1, test=false]
  bundle:
    stage: bundle
    checkpoints: {backbone: backbone/last, matcher: matcher/last}
    out: ${runs}/weights.pt
    data: synthetic_mini
    commands: dfgat-recipe recipe=mini
  eval:
    stage: evaluate
    overrides: [data=synthetic_mini, "weights=${runs}/weights.pt", "methods=[icp_identity,dfgat]",
                "num_pairs=${eval_pairs}", "torch_threads=${torch_threads}"]
  report:
    stage: report
    of: ${runs}/eval
    out: ${runs}/report
done_message: "report: ${runs}/report/report.md"
