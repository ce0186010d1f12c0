#!/usr/bin/env bash
# Trains the weights that ship with dfgat (src/dfgat/weights/dfgat_synthetic.pt) from scratch
# on the embedded synthetic data with a different sensor per sequence. CPU-sized: about 45 minutes on
# 2 cores. Each stage is skipped when its output exists, so a killed run restarts where it stopped.
#   bash scripts/train_weights.sh [OUT]
set -euo pipefail
out=${1:-src/dfgat/weights/dfgat_synthetic.pt}
data=synthetic_mixed
runs=logs/weights
threads=${TORCH_THREADS:-1}

dfgat-synth data=$data sensor=mixed
dfgat-pairs data=$data
source "$(dirname "$0")/stages.sh"
train_once $runs/backbone dfgat-train-backbone experiment=backbone_mini data=$data
# the last epoch's weights: on the small synthetic val split registration success ties early, so the
# monitored "best" checkpoint can be an early, less trained one
backbone=$runs/backbone/checkpoints/last.ckpt
dfgat-extract data=$data ckpt_path="$backbone" torch_threads=$threads
train_once $runs/matcher dfgat-train experiment=demo data=$data model/loss=superglue \
  datamodule.num_keypoints=256 trainer.max_epochs=18
matcher=$(ls $runs/matcher/checkpoints/epoch_*.ckpt | tail -1)  # the best val/f1
python -m dfgat.weights export --backbone "$backbone" --matcher "$matcher" --out "$out" \
  --data "$data" --commands "bash scripts/train_weights.sh"
