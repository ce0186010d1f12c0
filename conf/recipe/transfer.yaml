# @package _global_
# The transfer recipe: the backbone on a 0.5 m first voxel, trained on the many 3-30 m pairs of a
# transfer protocol within `backbone_max_time`; its keypoint cache; a SuperGlue-loss matcher; one bundle.
#   dfgat-recipe recipe=transfer                         # the mixed data (the shipped backbone's)
#   dfgat-recipe recipe=transfer mix=indoor              # the candidate: 22 randomised street drives and 8 indoor storeys
#   dfgat-recipe recipe=transfer trainer=gpu backbone_max_time=00:02:00:00
name: transfer
mix: mixed          # mixed | indoor (mixes below)
runs: logs/${mixes.${mix}.runs}
out: ${runs}/dfgat_transfer.pt
backbone_max_time: "00:01:10:00"   # DD:HH:MM:SS
mixes:
  mixed:   # 11 street drives of five sensors, 592 train pairs, 12 matcher epochs
    data: synthetic_mixed
    sensor: mixed
    protocol: transfer
    matcher_epochs: 12
    runs: transfer
  indoor:  # 2,524 train pairs; the keypoint cache takes about 70 minutes here
    data: synthetic_indoor_mix
    sensor: randomized_indoor
    protocol: transfer
    matcher_epochs: 10
    runs: transfer_indoor
steps:
  synth:
    title: synthesise the drives (${mixes.${mix}.data}, sensor=${mixes.${mix}.sensor})
    stage: synthesise
    overrides: ["data=${mixes.${mix}.data}", "sensor=${mixes.${mix}.sensor}"]
  pairs_transfer:
    title: "pairs: ${mixes.${mix}.protocol} (train, val)"
    stage: pairs
    overrides: ["data=${mixes.${mix}.data}", "protocol=${mixes.${mix}.protocol}", "splits=[train,val]"]
  backbone:
    title: backbone (max_time ${backbone_max_time})
    stage: train_backbone
    overrides: [experiment=backbone_transfer, "data=${mixes.${mix}.data}", "protocol=${mixes.${mix}.protocol}",
                "+trainer.max_time=${backbone_max_time}", test=false]
  extract:
    title: keypoint cache (two headings per train frame, one per val frame)
    stage: extract
    overrides: ["data=${mixes.${mix}.data}", "protocol=${mixes.${mix}.protocol}", "splits=[train,val]",
                cache_name=transfer, "headings={train:2,val:1,test:1}", settings.keypoint_radius=1.5,
                "torch_threads=${torch_threads}"]
    checkpoints: {ckpt_path: backbone/last}
  matcher:
    title: matcher
    stage: train_matcher
    overrides: [experiment=demo, "data=${mixes.${mix}.data}", "protocol=${mixes.${mix}.protocol}",
                cache_name=transfer, model/loss=superglue, datamodule.num_keypoints=256,
                "trainer.max_epochs=${mixes.${mix}.matcher_epochs}", test=false]
  bundle:
    title: bundle
    stage: bundle
    checkpoints: {backbone: backbone/last, matcher: matcher/best}
    out: ${out}
    data: ${mixes.${mix}.data}
    commands: dfgat-recipe recipe=transfer mix=${mix}
    keypoint_radius: 1.5
done_message: "weights: ${out}"
