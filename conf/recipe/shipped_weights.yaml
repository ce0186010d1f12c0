# @package _global_
# The weights that ship with dfgat (src/dfgat/weights/dfgat_synthetic.pt), from scratch on the
# embedded synthetic data, in two parts (MODEL_CARD.md):
#   1. the transfer backbone: a 0.5 m first voxel over 592 mixed-sensor pairs at 3-30 m, within
#      backbone_max_time (default 65 minutes), bundled with a SuperGlue-loss matcher (logs/transfer);
#   2. the shipped matcher on that backbone: the balanced gap loss on the synthetic HDL-64E standard
#      pairs, 256 keypoints, 30 epochs (logs/matcher).
# About 1 h 45 min for part 1 and 30 minutes for part 2 on 2 CPU cores.
#   dfgat-recipe recipe=shipped_weights [out=logs/shipped/dfgat_synthetic.pt] [backbone_max_time=00:01:05:00]
name: shipped_weights
runs: logs
out: src/dfgat/weights/dfgat_synthetic.pt
backbone_max_time: "00:01:05:00"
transfer_bundle: ${runs}/transfer/dfgat_transfer.pt
steps:
  transfer_synth:
    dir: transfer/synth
    title: synthesise the mixed-sensor drives
    stage: synthesise
    overrides: [data=synthetic_mixed, sensor=mixed]
  transfer_pairs:
    dir: transfer/pairs_transfer
    title: "pairs: transfer (train, val)"
    stage: pairs
    overrides: [data=synthetic_mixed, protocol=transfer, "splits=[train,val]"]
  transfer_backbone:
    dir: transfer/backbone
    title: backbone (max_time ${backbone_max_time})
    stage: train_backbone
    overrides: [experiment=backbone_transfer, data=synthetic_mixed, protocol=transfer,
                "+trainer.max_time=${backbone_max_time}", test=false]
  transfer_extract:
    dir: transfer/extract
    title: keypoint cache of the transfer backbone
    stage: extract
    overrides: [data=synthetic_mixed, protocol=transfer, "splits=[train,val]", cache_name=transfer,
                "headings={train:2,val:1,test:1}", settings.keypoint_radius=1.5, "torch_threads=${torch_threads}"]
    checkpoints: {ckpt_path: transfer_backbone/last}
  transfer_matcher:
    dir: transfer/matcher
    title: SuperGlue-loss matcher on the transfer cache
    stage: train_matcher
    overrides: [experiment=demo, data=synthetic_mixed, protocol=transfer, cache_name=transfer,
                model/loss=superglue, datamodule.num_keypoints=256, trainer.max_epochs=12, test=false]
  transfer_bundle:
    dir: transfer/bundle
    title: the transfer bundle
    stage: bundle
    checkpoints: {backbone: transfer_backbone/last, matcher: transfer_matcher/best}
    out: ${transfer_bundle}
    data: synthetic_mixed
    commands: dfgat-recipe recipe=transfer mix=mixed
    keypoint_radius: 1.5
  synth:
    dir: matcher/synth
    title: synthesise the HDL-64E drives (data=synthetic)
    stage: synthesise
    overrides: [data=synthetic]
  pairs:
    dir: matcher/pairs
    title: "pairs: standard (ICP-refined)"
    stage: pairs
    overrides: [data=synthetic]
  extract:
    dir: matcher/extract
    title: keypoint cache of the transfer backbone
    stage: extract
    overrides: [data=synthetic, "ckpt_path=${transfer_bundle}", cache_name=matcher, settings.keypoint_radius=1.5,
                "headings={train:2,val:1,test:1}", "torch_threads=${torch_threads}"]
  matcher:
    dir: matcher/train
    title: matcher (gap_balanced, 256 keypoints, 30 epochs)
    stage: train_matcher
    overrides: [experiment=demo, data=synthetic, cache_name=matcher, model/loss=gap_balanced,
                datamodule.num_keypoints=256, seed=0, test=false,
                model.attention_kernel=gathered]  # the shipped matcher's sum order: repeats it bit for bit
  bundle:
    dir: matcher/bundle
    title: the shipped bundle
    stage: bundle
    backbone: ${transfer_bundle}
    checkpoints: {matcher: matcher/best}
    out: ${out}
    data: synthetic (matcher); the backbone's own data
    commands: dfgat-recipe recipe=shipped_weights (see MODEL_CARD.md)
    keypoint_radius: 1.5
done_message: "weights: ${out}"
