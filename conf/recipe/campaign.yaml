# @package _global_
# The campaign that trains the next shipped weights (issue 30), end to end and resumable anywhere:
# the campaign's drives (data=synthetic_campaign sensor=campaign: streets of the spinning presets and
# the rosette, indoor storeys of the solid-state grid, the rosette and the wide-field heads, sensors
# randomised), their pairs by predicted overlap (protocol=campaign), then the backbone warm-started
# from the shipped one (experiment=backbone_campaign, 10 of its 24 epochs of 1,600 pairs: about 2.5
# hours on 2 CPU cores, run in chunks: a killed run resumes from its last.ckpt and repeats the run
# that was not killed, epoch for epoch). `backbone_max_time` caps the backbone's total time over all its chunks.
# Then the matcher on the new backbone's keypoints (experiment=matcher_campaign: warm-started from the
# shipped matcher, the balanced gap loss, no fixed length: the learning rate drops and the run stops
# when val F1 stops rising) at 512 keypoints, bundled with the backbone (`out`), and the bundle is
# evaluated. The first run (2026-12-23/24, lost with its machine at the matcher's epoch 14) trained
# 256 keypoints too: its best val success 88.9 % against 512's 92.6 % (synthetic campaign val pairs),
# so the rerun trains 512 only; a bundle_best step still records the choice.
#   nohup dfgat-recipe recipe=campaign > logs/campaign/recipe.log 2>&1 &     # again after a stop: it resumes
#   python bench/campaign_curve.py logs/campaign                             # the val curve so far
name: campaign
runs: logs/campaign
# DD:HH:MM:SS, over all the chunks (Lightning keeps the time in last.ckpt): a cap above the 24 epochs'
# 6.5 hours measured here (raised from 6 h at epoch 10, so that the run ends by its epochs, as a rerun
# on any machine does, not by the clock)
backbone_max_time: "00:08:00:00"
out: ${runs}/dfgat_campaign.pt      # the bundle; shipped as src/dfgat/weights/dfgat_synthetic.pt when it wins
steps:
  synth:
    title: synthesise the campaign's drives (data=synthetic_campaign, sensor=campaign)
    stage: synthesise
    overrides: [data=synthetic_campaign, sensor=campaign]
  pairs:
    title: "pairs: campaign (by predicted overlap)"
    stage: pairs
    overrides: [data=synthetic_campaign, protocol=campaign]
  backbone:
    title: backbone warm-started from the shipped one (max_time ${backbone_max_time})
    stage: train_backbone
    # 10 of the experiment's 24 epochs: the first run's val curve was flat from epoch 5 and its best
    # checkpoint epoch 9 (98.3 %; epochs 10 and 11 scored 93.3 and 91.7 %; docs/benchmarks.md,
    # "Training in progress"), so the rerun stops after epoch 9 and gives the time to the matcher
    overrides: [experiment=backbone_campaign, "+trainer.max_time=${backbone_max_time}", trainer.max_epochs=10,
                test=false]
  backbone_bundle:
    title: the new backbone under the shipped matcher (the curve's and the extraction's bundle)
    stage: bundle
    checkpoints: {backbone: backbone/best}
    matcher: shipped
    out: ${runs}/backbone_bundle.pt
    data: synthetic_campaign (backbone); the shipped matcher
    commands: dfgat-recipe recipe=campaign
    keypoint_radius: 1.5
  extract:
    title: keypoint cache of the new backbone (512 keypoints a scan; train and val)
    stage: extract
    overrides: [data=synthetic_campaign, protocol=campaign, "splits=[train,val]", cache_name=campaign,
                settings.num_keypoints=512, settings.keypoint_radius=1.5, "headings={train:2,val:1,test:1}",
                "torch_threads=${torch_threads}"]
    checkpoints: {ckpt_path: backbone/best}
  matcher_k512:
    title: matcher, 512 keypoints (until val F1 stops rising)
    stage: train_matcher
    overrides: [experiment=matcher_campaign, datamodule.num_keypoints=512, seed=0, test=false]
  bundle:
    title: the bundle (the 512-keypoint matcher's best checkpoint by val F1; its val success recorded)
    stage: bundle_best
    candidates: {k512: "${runs}/matcher_k512"}
    monitor: val/selection
    checkpoints: {backbone: backbone/best}
    out: ${out}
    data: synthetic_campaign (backbone and matcher)
    commands: dfgat-recipe recipe=campaign (see MODEL_CARD.md)
    keypoint_radius: 1.5
  eval_dev:
    title: the shared real dev drives (random headings; FPFH + RANSAC and KISS-Matcher beside)
    stage: evaluate
    overrides: [data=real_dev, data.max_pairs_per_set=20, robustness=true,
                "methods=[fpfh_ransac,kiss_matcher,keypoints_ransac,dfgat]", "weights=${out}",
                "torch_threads=${torch_threads}"]
done_message: "weights: ${out}"
