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
backbone=$(ls $runs/backbone/checkpoints/epoch_*.ckpt 2>/dev/null | tail -1 || true)
if [ -z "$backbone" ]; then
  resume=$([ -f $runs/backbone/checkpoints/last.ckpt ] && echo "ckpt_path=$runs/backbone/checkpoints/last.ckpt" || true)
  dfgat-train-backbone experiment=backbone_mini data=$data hydra.run.dir=$runs/backbone \
    callbacks.progress_bar=null $resume
  backbone=$(ls $runs/backbone/checkpoints/epoch_*.ckpt | tail -1)
fi
dfgat-extract data=$data ckpt_path="$backbone" torch_threads=$threads
matcher=$(ls $runs/matcher/checkpoints/epoch_*.ckpt 2>/dev/null | tail -1 || true)
if [ -z "$matcher" ]; then
  dfgat-train experiment=demo data=$data model/loss=superglue datamodule.num_keypoints=256 \
    trainer.max_epochs=18 hydra.run.dir=$runs/matcher callbacks.progress_bar=null
  matcher=$(ls $runs/matcher/checkpoints/epoch_*.ckpt | tail -1)
fi
python -m dfgat.weights export --backbone "$backbone" --matcher "$matcher" --out "$out" \
  --data "$data" --commands "bash scripts/train_weights.sh"
