#!/usr/bin/env bash
# The recipe of the shipped weights (scripts/train_weights.sh calls it; issue 12, real transfer): the backbone on a 0.5 m first
# voxel, trained on the many 3-30 m pairs of `protocol=transfer_indoor_mix`: 22 street drives with
# domain-randomised sensors and 8 indoor storeys (data=synthetic_indoor_mix); keypoint cache; matcher;
# one bundle. Every stage resumes or is skipped when its output exists.
#   bash scripts/train_transfer.sh [OUT] [BACKBONE_MAX_TIME]     # e.g. 00:01:10:00 (DD:HH:MM:SS)
set -euo pipefail
out=${1:-logs/transfer/dfgat_transfer.pt}
max_time=${2:-00:01:10:00}
bin=${DFGAT_BIN:-.venv/bin}
data=synthetic_indoor_mix
protocol=transfer_indoor_mix
runs=${DFGAT_RUNS:-logs/transfer}  # run folders (resume from here)
threads=${TORCH_THREADS:-1}
source "$(dirname "$0")/stages.sh"
start=$(date +%s)
stamp() { echo "[transfer] $1 ($(( $(date +%s) - start )) s)"; }

stamp "1/6 synthesise the street drives and indoor storeys"
$bin/dfgat-synth data=$data sensor=randomized_indoor hydra.run.dir=$runs/synth
stamp "2/6 pairs: transfer protocol (train, val)"
$bin/dfgat-pairs data=$data protocol=$protocol 'splits=[train,val]' hydra.run.dir=$runs/pairs_transfer
stamp "3/6 backbone (max_time $max_time)"
train_once $runs/backbone $bin/dfgat-train-backbone experiment=backbone_transfer data=$data \
  protocol=$protocol +trainer.max_time=$max_time test=false
backbone=$runs/backbone/checkpoints/last.ckpt  # the true last step (LastCheckpoint)
stamp "4/6 keypoint cache"
# one heading per train pair (about 2,300 entries, 15 minutes here): the pairs are many and varied
$bin/dfgat-extract data=$data protocol=$protocol 'splits=[train,val]' ckpt_path="$backbone" \
  cache_name=transfer 'headings={train:1,val:1,test:1}' settings.keypoint_radius=1.5 \
  torch_threads=$threads hydra.run.dir=$runs/extract
stamp "5/6 matcher"
train_once $runs/matcher $bin/dfgat-train experiment=demo data=$data protocol=$protocol \
  cache_name=transfer model/loss=superglue datamodule.num_keypoints=256 trainer.max_epochs=10 test=false
matcher=$(ls $runs/matcher/checkpoints/epoch_*.ckpt | tail -1)  # the best val/f1
stamp "6/6 bundle"
$bin/python -m dfgat.weights export --backbone "$backbone" --matcher "$matcher" --out "$out" \
  --data "$data" --commands "bash scripts/train_transfer.sh" --keypoint-radius 1.5
stamp "done: $out"
