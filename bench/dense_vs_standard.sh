#!/usr/bin/env bash
# Does more training data make the matcher match? The demo matcher (width 64, 5 layers,
# 128 keypoints, SuperGlue loss) trained on the dense protocol (every frame of the synthetic train
# drives with a partner within 0-11 m and one 5-30 m away: 3,514 pairs instead of standard's 134),
# on the shipped backbone's keypoints, then tested on standard's test pairs, the same cache entries
# bench/ablation_seeds.sh tests on: compare its test F1 with that sweep's superglue rows.
# Cost on 2 CPU cores: the dense pairs 3.5 minutes, their cache (4,200 entries) about 30 minutes,
# training EPOCHS epochs (about 440 steps each) per seed. Resumable: finished stages are skipped and
# a killed training resumes from its last.ckpt.
#   bash bench/ablation_seeds.sh ablation_loss   # first: the standard data, cache and the baseline rows
#   SEEDS="0 1" EPOCHS=6 bash bench/dense_vs_standard.sh [OUT (logs/dense)]
#   LOSS=gap_balanced KEYPOINTS=256 EPOCHS=4 bash bench/dense_vs_standard.sh
set -euo pipefail
cd "$(dirname "$0")/.."
bin=.venv/bin
out=${1:-logs/dense}
seeds=${SEEDS:-0}
epochs=${EPOCHS:-6}
loss=${LOSS:-superglue}
keypoints=${KEYPOINTS:-128}
tag=$loss; [ "$keypoints" = 128 ] || tag=${loss}_k$keypoints
source scripts/stages.sh
mkdir -p $out
start=$(date +%s); stamp() { echo "[dense] $1 ($(( $(date +%s) - start )) s)"; }
stamp "dense pairs (data=synthetic, protocol=dense, train and val)"
$bin/dfgat-pairs data=synthetic protocol=dense 'splits=[train,val]' num_workers=1 hydra.run.dir=$out/pairs
stamp "keypoint cache of the shipped backbone"
$bin/dfgat-extract data=synthetic protocol=dense ckpt_path=src/dfgat/weights/dfgat_synthetic.pt cache_name=shipped \
  settings.keypoint_radius=1.5 'splits=[train,val]' 'headings={train:2,val:1}' torch_threads=1 \
  hydra.run.dir=$out/extract
for seed in $seeds; do
  run=$out/train_${tag}_s$seed
  stamp "train seed $seed ($epochs epochs, model/loss=$loss, $keypoints keypoints)"
  # milestone at two thirds of the run, as demo's 20 of 30; 40 val batches (320 of 1,126 val pairs)
  train_once $run $bin/dfgat-train experiment=demo data=synthetic protocol=dense cache_name=shipped \
    model/loss=$loss datamodule.num_keypoints=$keypoints seed=$seed test=false trainer.max_epochs=$epochs trainer.check_val_every_n_epoch=1 \
    trainer.limit_val_batches=40 "model.scheduler.milestones=[$(( epochs * 2 / 3 ))]"
  best=$(ls $run/checkpoints/epoch_*.ckpt | tail -1)
  stamp "test $best on the standard test pairs"
  [ -f $out/test_${tag}_s$seed/csv/version_0/metrics.csv ] || $bin/dfgat-test-matcher ckpt_path=$best \
    experiment=demo data=synthetic protocol=standard cache_name=shipped model/loss=$loss \
    datamodule.num_keypoints=$keypoints seed=$seed callbacks.progress_bar=null hydra.run.dir=$out/test_${tag}_s$seed
done
stamp "report"
$bin/dfgat-report $out
stamp done
