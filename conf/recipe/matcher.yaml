# @package _global_
# The shipped matcher's recipe: a new matcher on a bundle's (or a backbone checkpoint's) backbone. The
# synthetic HDL-64E drives and their standard pairs, the backbone's keypoint cache (two headings per
# train frame), the demo matcher (width 64, 5 layers) on 256 keypoints with the balanced gap loss for
# 30 epochs, its best val-F1 checkpoint bundled with the same backbone. About 30 minutes on 2 CPU cores.
#   dfgat-recipe recipe=matcher backbone=src/dfgat/weights/dfgat_synthetic.pt [out=logs/matcher/dfgat.pt]
name: matcher
runs: logs/matcher
backbone: ???   # a weights bundle or a dfgat-train-backbone checkpoint
out: ${runs}/dfgat.pt
steps:
  synth:
    title: synthesise the drives (data=synthetic)
    stage: synthesise
    overrides: [data=synthetic]
  pairs:
    title: "pairs: standard (ICP-refined)"
    stage: pairs
    overrides: [data=synthetic]
  extract:
    title: keypoint cache of ${backbone}
    stage: extract
    overrides: [data=synthetic, "ckpt_path=${backbone}", cache_name=matcher, settings.keypoint_radius=1.5,
                "headings={train:2,val:1,test:1}", "torch_threads=${torch_threads}"]
  train:
    title: matcher (gap_balanced, 256 keypoints, 30 epochs)
    stage: train_matcher
    overrides: [experiment=demo, data=synthetic, cache_name=matcher, model/loss=gap_balanced,
                datamodule.num_keypoints=256, seed=0, test=false,
                model.attention_kernel=gathered]  # the shipped matcher's sum order: repeats it bit for bit
  bundle:
    title: bundle
    stage: bundle
    backbone: ${backbone}
    checkpoints: {matcher: train/best}
    out: ${out}
    data: synthetic (matcher); the backbone's own data
    commands: dfgat-recipe recipe=matcher backbone=${backbone} (see MODEL_CARD.md)
    keypoint_radius: 1.5
done_message: "weights: ${out}"
