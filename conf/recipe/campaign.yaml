# @package _global_
# The campaign that trains the next shipped weights (issue 30), end to end and resumable anywhere:
# the campaign's drives (data=synthetic_campaign sensor=campaign: streets of the spinning presets and
# the rosette, indoor storeys of the solid-state grid, the rosette and the wide-field heads, sensors
# randomised), their pairs by predicted overlap (protocol=campaign), then the backbone warm-started
# from the shipped one (experiment=backbone_campaign: 24 epochs of 1,600 pairs, about 5 hours on 2
# CPU cores, run in chunks: a killed run resumes from its last.ckpt and repeats the run that was not
# killed, epoch for epoch). `backbone_max_time` caps the backbone's total time over all its chunks.
#   nohup dfgat-recipe recipe=campaign > logs/campaign/recipe.log 2>&1 &     # again after a stop: it resumes
#   python bench/campaign_curve.py logs/campaign                             # the val curve so far
name: campaign
runs: logs/campaign
backbone_max_time: "00:06:00:00"   # DD:HH:MM:SS, over all the chunks (Lightning keeps the time in last.ckpt)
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
    overrides: [experiment=backbone_campaign, "+trainer.max_time=${backbone_max_time}", test=false]
done_message: "backbone: ${runs}/backbone"
