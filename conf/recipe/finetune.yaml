# @package _global_
# Fine-tune dfgat on your own drive: a folder of consecutive scans in, fine-tuned weights and a
# before/after report out (about 30 minutes on 2 CPU cores for a 200-scan drive).
#   dfgat-recipe recipe=finetune data.scans=SCANS data.drive=NAME [weights=BUNDLE]
#     data.scans   a folder of scans (.pcd .ply .bin .npy ..., name order; or its velodyne/ folder)
#     data.drive   a name: the import lands in data/own/NAME, runs in logs/finetune/NAME
#     data.poses   a pose file (KITTI, TUM or 4x4 rows; default: KISS-ICP odometry)
#     data.pairs   your own ground-truth pairs instead of odometry partners
#     overrides=[...]  for every step, e.g. "overrides=['protocol.time_split.val=[0.5,0.75]']" for a short drive
# Steps: import + pairs by predicted overlap, split by time (protocol=own_finetune: train on the first
# 65 % of the drive, validate on the next 10 %, test on the last 25 %); the starting weights evaluated on
# the test part (reported) and on the val part (the baseline); the backbone fine-tuned (its best epoch
# by val registration success) and kept only when the bundle with it beats the baseline on val; the
# keypoint cache of the kept backbone; the matcher fine-tuned on it (best epoch by val registration
# success) and kept only when it beats the kept backbone's bundle on val and does not abstain (val F1
# 0); the pose stage chosen for the drive: ICP refinement (dfgat-register --icp) recommended when, on
# the val pairs, the kept bundle with it registers no fewer pairs and lands closer to the ground truth
# on clearly more of them (dfgat.workflow.keep.choose_refinement); the kept bundle evaluated on the
# same test pairs, with and without ICP; one report of both. A stage that beats nothing hands on the
# bundle it started from, byte for byte; the last line says which networks were kept, whether to
# refine by ICP, and why (also in <runs>/kept.txt and the report).
name: finetune
data:
  scans: ???
  drive: ???
  poses: null
  pairs: null
runs: logs/finetune/${data.drive}
weights: shipped          # the bundle to start from
backbone_epochs: 6
matcher_epochs: 12
methods: fpfh_ransac,kiss_matcher   # the baselines beside DFGAT in the "before" evaluation
common: [data=own, "data.drive=${data.drive}", protocol=own_finetune]   # before every step's own overrides
# the kept backbone's keypoint cache, in the extract step's folder: each run of the recipe has its own
keypoint_cache: ${runs}/extract/cache
# the val evaluations that decide what is kept: DFGAT's full default pose, sources at random headings
# (the networks are judged on the dfgat row; dfgat_icp, the same pose refined by ICP, decides the
# refinement)
val_eval: [split=val, robustness=true, "methods=[dfgat,dfgat_icp]"]
steps:
  pairs:
    title: import ${data.scans} and build the pairs (protocol=own_finetune)
    stage: pairs
    overrides: ["data.scans=${data.scans}", "data.poses=${data.poses}", "data.pairs=${data.pairs}"]
  eval_before:
    title: evaluate ${weights} on the test part
    stage: evaluate
    overrides: [split=test, robustness=true, "weights=${oc.select:_weights_file.${weights},${weights}}",
                "methods=[${methods},dfgat,dfgat_icp]"]
  val_start:
    title: "the baseline: ${weights} on the val part"
    stage: evaluate
    overrides: ${concat:${val_eval},["weights=${oc.select:_weights_file.${weights},${weights}}"]}
  backbone:
    title: fine-tune the backbone
    stage: train_backbone
    overrides: [experiment=backbone_finetune, "init_weights=${weights}", "trainer.max_epochs=${backbone_epochs}", test=false]
  bundle_backbone:
    title: the fine-tuned backbone under the starting matcher
    stage: bundle
    checkpoints: {backbone: backbone/best}
    matcher: ${weights}
    out: ${runs}/candidates/backbone.pt
    data: own_${data.drive} (protocol own_finetune, train split)
    commands: dfgat-recipe recipe=finetune data.scans=${data.scans} data.drive=${data.drive} weights=${weights}
    keypoint_radius: 1.5
  val_backbone:
    title: the fine-tuned backbone on the val part
    stage: evaluate
    overrides: ${concat:${val_eval},["weights=${runs}/candidates/backbone.pt"]}
  keep_backbone:
    title: keep the backbone that wins on val
    stage: keep
    network: backbone
    start: ${weights}
    candidate: ${runs}/candidates/backbone.pt
    start_eval: ${runs}/val_start
    candidate_eval: ${runs}/val_backbone
    out: ${runs}/kept/backbone.pt
  extract:
    title: keypoint cache of the kept backbone
    stage: extract
    overrides: ["splits=[train,val]", "cache_dir=${keypoint_cache}", "headings={train:2,val:1,test:1}",
                settings.keypoint_radius=1.5, "torch_threads=${torch_threads}", "ckpt_path=${runs}/kept/backbone.pt"]
  matcher:
    title: fine-tune the matcher
    stage: train_matcher
    overrides: [experiment=finetune, "init_weights=${runs}/kept/backbone.pt", "cache_dir=${keypoint_cache}",
                "trainer.max_epochs=${matcher_epochs}", test=false]
  bundle_matcher:
    title: the fine-tuned matcher on the kept backbone
    stage: bundle
    backbone: ${runs}/kept/backbone.pt
    checkpoints: {matcher: matcher/best}
    out: ${runs}/candidates/matcher.pt
    data: own_${data.drive} (protocol own_finetune, train split)
    commands: dfgat-recipe recipe=finetune data.scans=${data.scans} data.drive=${data.drive} weights=${weights}
    keypoint_radius: 1.5
  val_matcher:
    title: the fine-tuned matcher on the val part
    stage: evaluate
    overrides: ${concat:${val_eval},["weights=${runs}/candidates/matcher.pt"]}
  keep_matcher:
    title: keep the matcher that wins on val
    stage: keep
    network: matcher
    start: ${runs}/kept/backbone.pt
    candidate: ${runs}/candidates/matcher.pt
    start_verdict: ${runs}/kept/backbone.json
    candidate_eval: ${runs}/val_matcher
    out: ${runs}/weights.pt
  refinement:
    title: refine the pose by ICP on this drive? (the kept weights' val pairs, with and without)
    stage: refinement
    verdict: ${runs}/weights.json
    out: ${runs}/refinement.json
  kept:
    title: which networks were kept, and the pose
    stage: kept
    verdicts: [ "${runs}/kept/backbone.pt", "${runs}/weights.pt" ]
    refinement: ${runs}/refinement.json
    start_name: ${weights}
    out: ${runs}/kept.txt
  eval_after:
    title: evaluate the kept weights on the same test pairs (with and without ICP)
    stage: evaluate
    overrides: [split=test, robustness=true, "weights=${runs}/weights.pt", "methods=[dfgat,dfgat_icp]"]
  report:
    title: one report of both
    stage: report
    of: ${runs}
    out: ${runs}/report
    heading: "Fine-tuning on ${data.drive}: before and after"
    notes_from: ${runs}/kept.txt
_weights_file:
  shipped: null   # dfgat-eval's weights=null is the shipped bundle
done_message: "weights ${runs}/weights.pt, report ${runs}/report/report.md"
