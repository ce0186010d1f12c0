# @package _global_
# Does more training data make the matcher match? The demo matcher (width 64, 5 layers, `keypoints`
# keypoints, `loss`) trained on the dense protocol (every frame of the synthetic train drives with a
# partner within 0-11 m and one 5-30 m away: 3,514 pairs instead of standard's 134), on the shipped
# backbone's keypoints, then tested on standard's test pairs, the same cache entries the ablation
# recipe tests on: compare its test F1 with that sweep's rows. Cost on 2 CPU cores: the dense pairs
# 3.5 minutes, their cache (4,200 entries) about 30 minutes, training `epochs` epochs (about 440
# steps each). Run `dfgat-recipe recipe=ablation` first (the standard data and cache).
#   dfgat-recipe recipe=bench_dense [seed=1] [epochs=6 milestone=4] [loss=gap_balanced keypoints=256]
name: bench_dense
runs: logs/dense
seed: 0
epochs: 6
milestone: 4    # the learning-rate step, two thirds of the epochs (as demo's 20 of 30)
loss: superglue
keypoints: 128
tag: ${loss}_k${keypoints}_s${seed}
steps:
  pairs:
    title: dense pairs (data=synthetic, protocol=dense, train and val)
    stage: pairs
    overrides: [data=synthetic, protocol=dense, "splits=[train,val]", num_workers=1]
  extract:
    title: keypoint cache of the shipped backbone
    stage: extract
    overrides: [data=synthetic, protocol=dense, ckpt_path=src/dfgat/weights/dfgat_synthetic.pt, cache_name=shipped,
                settings.keypoint_radius=1.5, "splits=[train,val]", "headings={train:2,val:1}", "torch_threads=${torch_threads}"]
  train:
    dir: train_${tag}
    title: train seed ${seed} (${epochs} epochs, model/loss=${loss}, ${keypoints} keypoints)
    stage: train_matcher
    # milestone at two thirds of the run, as demo's 20 of 30; 40 val batches (320 of 1,126 val pairs)
    overrides: [experiment=demo, data=synthetic, protocol=dense, cache_name=shipped, "model/loss=${loss}",
                "datamodule.num_keypoints=${keypoints}", "seed=${seed}", test=false, "trainer.max_epochs=${epochs}",
                trainer.check_val_every_n_epoch=1, trainer.limit_val_batches=40,
                "model.scheduler.milestones=[${milestone}]"]
  test:
    dir: test_${tag}
    title: test the best checkpoint on the standard test pairs
    stage: test_matcher
    overrides: [experiment=demo, data=synthetic, protocol=standard, cache_name=shipped, "model/loss=${loss}",
                "datamodule.num_keypoints=${keypoints}", "seed=${seed}"]
    checkpoints: {ckpt_path: train/best}
  report:
    stage: report
    of: ${runs}
done_message: "report: ${runs}/report/report.md"
