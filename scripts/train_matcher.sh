#!/usr/bin/env bash
# The shipped matcher's recipe: a new matcher on a bundle's backbone. The synthetic
# HDL-64E drives (data=synthetic) and their standard pairs, the backbone's keypoint cache (two
# headings per train frame), the demo matcher (width 64, 5 layers) on 256 keypoints with the balanced
# gap loss (model/loss=gap_balanced) for 30 epochs, its best val-F1 checkpoint bundled with the same
# backbone. About 30 minutes on 2 CPU cores (synth 6, pairs 5, cache 9, matcher 9-14); every stage
# resumes or is skipped when its output exists.
#   bash scripts/train_matcher.sh BACKBONE_BUNDLE [OUT (logs/matcher/dfgat.pt)]
#   bash scripts/train_matcher.sh src/dfgat/weights/dfgat_synthetic.pt logs/matcher/dfgat.pt
set -euo pipefail
backbone=${1:?usage: train_matcher.sh BACKBONE_BUNDLE [OUT]}
out=${2:-logs/matcher/dfgat.pt}
bin=${DFGAT_BIN:-.venv/bin}
runs=${DFGAT_RUNS:-logs/matcher}
trainer=${TRAINER:-cpu}
device=$([ "$trainer" = cpu ] && echo cpu || echo cuda)
source "$(dirname "$0")/stages.sh"
start=$(date +%s)
stamp() { echo "[matcher] $1 ($(( $(date +%s) - start )) s)"; }
[ -f "$backbone" ] || { echo "train_matcher.sh: $backbone: no such weights bundle or backbone checkpoint" >&2; exit 2; }

stamp "1/5 synthesise the drives (data=synthetic)"
$bin/dfgat-synth data=synthetic hydra.run.dir=$runs/synth
stamp "2/5 pairs: standard (ICP-refined)"
$bin/dfgat-pairs data=synthetic hydra.run.dir=$runs/pairs
stamp "3/5 keypoint cache of $backbone"
$bin/dfgat-extract data=synthetic ckpt_path="$backbone" cache_name=matcher settings.keypoint_radius=1.5 \
  'headings={train:2,val:1,test:1}' torch_threads=1 device=$device hydra.run.dir=$runs/extract
stamp "4/5 matcher (gap_balanced, 256 keypoints, 30 epochs)"
train_once $runs/train $bin/dfgat-train experiment=demo data=synthetic cache_name=matcher \
  model/loss=gap_balanced datamodule.num_keypoints=256 trainer=$trainer seed=0 test=false
matcher=$(ls $runs/train/checkpoints/epoch_*.ckpt | tail -1)  # the best val/f1
stamp "5/5 bundle"
$bin/python -m dfgat.weights export --backbone "$backbone" --matcher "$matcher" --out "$out" \
  --data "synthetic (matcher); the backbone's own data" \
  --commands "bash scripts/train_matcher.sh $backbone (see MODEL_CARD.md)" --keypoint-radius 1.5
stamp "done: $out"
