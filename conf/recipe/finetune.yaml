# @package _global_
# Fine-tune dfgat on your own drive: a folder of consecutive scans in, fine-tuned weights and a
# before/after report out (about 30 minutes on 2 CPU cores for a 200-scan drive).
#   dfgat-recipe recipe=finetune data.scans=SCANS data.drive=NAME [weights=BUNDLE]
#     data.scans   a folder of scans (.pcd .ply .bin .npy ..., name order; or its velodyne/ folder)
#     data.drive   a name: the import lands in data/own/NAME, runs in logs/finetune/NAME
#     data.poses   a pose file (KITTI, TUM or 4x4 rows; default: KISS-ICP odometry)
#     data.pairs   your own ground-truth pairs instead of odometry partners
#     overrides=[...]  for every step, e.g. "overrides=['protocol.time_split.val=[0.5,0.75]']" for a short drive
# Steps: import + ICP-refined pairs split by time (protocol=own_finetune: train on the first 65 % of the
# drive, test on the last 25 %), evaluation of `weights` on the test part, backbone fine-tune, keypoint
# cache, matcher fine-tune, bundle, evaluation of the bundle on the same test pairs, one report of both.
name: finetune
data:
  scans: ???
  drive: ???
  poses: null
  pairs: null
runs: logs/finetune/${data.drive}
weights: shipped          # the bundle to start from
backbone_epochs: 3
matcher_epochs: 8
methods: fpfh_ransac,kiss_matcher   # the baselines beside DFGAT in the "before" evaluation
common: [data=own, "data.drive=${data.drive}", protocol=own_finetune]   # before every step's own overrides
steps:
  pairs:
    title: import ${data.scans} and build the pairs (protocol=own_finetune)
    stage: pairs
    overrides: ["data.scans=${data.scans}", "data.poses=${data.poses}", "data.pairs=${data.pairs}"]
  eval_before:
    title: evaluate ${weights} on the test part
    stage: evaluate
    overrides: [split=test, robustness=true, "weights=${oc.select:_weights_file.${weights},${weights}}",
                "methods=[${methods},dfgat]"]
  backbone:
    title: fine-tune the backbone
    stage: train_backbone
    overrides: [experiment=backbone_finetune, "init_weights=${weights}", "trainer.max_epochs=${backbone_epochs}", test=false]
  extract:
    title: keypoint cache of the fine-tuned backbone
    stage: extract
    overrides: ["splits=[train,val]", cache_name=finetune, "headings={train:2,val:1,test:1}",
                settings.keypoint_radius=1.5, "torch_threads=${torch_threads}"]
    checkpoints: {ckpt_path: backbone/last}
  matcher:
    title: fine-tune the matcher
    stage: train_matcher
    overrides: [experiment=finetune, "init_weights=${weights}", "trainer.max_epochs=${matcher_epochs}", test=false]
  bundle:
    title: bundle
    stage: bundle
    checkpoints: {backbone: backbone/last, matcher: matcher/best}
    out: ${runs}/weights.pt
    data: own_${data.drive} (protocol own_finetune, train split)
    commands: dfgat-recipe recipe=finetune data.scans=${data.scans} data.drive=${data.drive} weights=${weights}
    keypoint_radius: 1.5
  eval_after:
    title: evaluate the fine-tuned weights on the same test pairs
    stage: evaluate
    overrides: [split=test, robustness=true, "weights=${runs}/weights.pt", "methods=[dfgat]"]
  report:
    title: one report of both
    stage: report
    of: ${runs}
    out: ${runs}/report
    heading: "Fine-tuning on ${data.drive}: before and after"
_weights_file:
  shipped: null   # dfgat-eval's weights=null is the shipped bundle
done_message: "weights ${runs}/weights.pt, report ${runs}/report/report.md"
