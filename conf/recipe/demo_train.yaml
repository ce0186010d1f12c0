# @package _global_
# make demo-train: the demo with the backbone and the matcher trained from scratch on synthetic_demo
# (about 30 minutes on 2 CPU cores), bundled, evaluated like the shipped weights.
name: demo_train
runs: logs/demo/train
steps:
  synth:
    title: synthesise all drives
    stage: synthesise
    overrides: [data=synthetic_demo]
  pairs:
    title: pairs with ICP-refined ground truth
    stage: pairs
    overrides: [data=synthetic_demo]
  backbone:
    title: train the backbone from scratch
    stage: train_backbone
    overrides: [experiment=backbone_demo, data=synthetic_demo]
  extract:
    title: extract the keypoint cache
    stage: extract
    overrides: [data=synthetic_demo, cache_name=demo_train, "torch_threads=${torch_threads}"]
    checkpoints: {ckpt_path: backbone/last}
  matcher:
    title: train the matcher
    stage: train_matcher
    overrides: [experiment=demo, data=synthetic_demo, cache_name=demo_train, model/loss=superglue,
                datamodule.num_keypoints=256, trainer.max_epochs=15]
  bundle:
    title: bundle the backbone's last and the matcher's best (val/f1) checkpoint
    stage: bundle
    checkpoints: {backbone: backbone/last, matcher: matcher/best}
    out: ${runs}/weights.pt
    data: synthetic_demo
    commands: dfgat-recipe recipe=demo_train
  eval:
    title: evaluate the trained weights
    stage: evaluate
    overrides: [data=synthetic_demo, "weights=${runs}/weights.pt", "torch_threads=${torch_threads}",
                other_settings=set_aside]
done_message: "report: ${runs}/eval/report/report.html (also report.md and the per-pair CSV in ${runs}/eval)"
