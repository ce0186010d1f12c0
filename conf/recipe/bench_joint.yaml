# @package _global_
# experiment=joint against the two-stage recipe on the same pairs: the shipped weights (backbone and
# matcher trained apart), the joint fine-tune, the joint fine-tune with the backbone's batch-norm
# statistics frozen, and the control that trains the matcher alone (backbone frozen), each run
# `epochs` epochs on synthetic_demo's standard train pairs from the shipped weights; then the joint
# module's test (matching, repeatability) and dfgat-eval (registration, DFGAT without ICP) of each on
# the test split, and one report. About 15 minutes on 2 CPU cores.
#   dfgat-recipe recipe=bench_joint [epochs=2]
name: bench_joint
runs: logs/joint
epochs: 2
steps:
  synth:
    stage: synthesise
    overrides: [data=synthetic_demo]
  pairs:
    stage: pairs
    overrides: [data=synthetic_demo]
  two_stage:
    title: the shipped networks under the joint module's test
    stage: train_matcher
    overrides: [experiment=joint, data=synthetic_demo, train=false]
  joint:
    stage: train_matcher
    overrides: [experiment=joint, data=synthetic_demo, "trainer.max_epochs=${epochs}"]
  joint_norm_frozen:
    stage: train_matcher
    overrides: [experiment=joint, data=synthetic_demo, "trainer.max_epochs=${epochs}", model.freeze_backbone_norm=true]
  frozen:
    stage: train_matcher
    overrides: [experiment=joint, data=synthetic_demo, "trainer.max_epochs=${epochs}", model.train_backbone=false]
  eval_shipped:
    stage: evaluate
    overrides: [data=synthetic_demo, "methods=[dfgat]", "torch_threads=${torch_threads}", num_keypoints=256]
  eval_joint:
    stage: evaluate
    overrides: [data=synthetic_demo, "methods=[dfgat]", "torch_threads=${torch_threads}", num_keypoints=256]
    checkpoints: {backbone_ckpt: joint/best, matcher_ckpt: joint/best}
  eval_joint_norm_frozen:
    stage: evaluate
    overrides: [data=synthetic_demo, "methods=[dfgat]", "torch_threads=${torch_threads}", num_keypoints=256]
    checkpoints: {backbone_ckpt: joint_norm_frozen/best, matcher_ckpt: joint_norm_frozen/best}
  eval_frozen:
    stage: evaluate
    overrides: [data=synthetic_demo, "methods=[dfgat]", "torch_threads=${torch_threads}", num_keypoints=256]
    checkpoints: {backbone_ckpt: frozen/best, matcher_ckpt: frozen/best}
  report:
    title: every run's test metrics and the four evaluations
    stage: report
    of: ${runs}
    heading: Joint against two-stage training
done_message: "report: ${runs}/report/report.md"
