#!/usr/bin/env bash
# The end-to-end demo on the embedded synthetic data (make demo / make demo-train).
#   bash scripts/demo.sh          # shipped weights: synthesise the test drives, build their pairs,
#                                 # evaluate DFGAT against FPFH + RANSAC and the other rows, report
#   bash scripts/demo.sh --train  # the same with the backbone and the matcher trained from scratch
# Every stage resumes or reuses what an earlier run wrote (data/, logs/demo/).
set -euo pipefail
source "$(dirname "$0")/stages.sh"
bin=${DFGAT_BIN:-.venv/bin}
data=synthetic_demo
runs=logs/demo
threads=${TORCH_THREADS:-1}
start=$(date +%s)
stamp() { echo "[demo] $1 ($(( $(date +%s) - start )) s)"; }

if [ "${1:-}" != "--train" ]; then
  stamp "1/3 synthesise the test drives (sequences 08-10)"
  $bin/dfgat-synth data=$data 'data.sequences=[8,9,10]' hydra.run.dir=$runs/synth
  stamp "2/3 test pairs with ICP-refined ground truth"
  $bin/dfgat-pairs data=$data 'splits=[test]' hydra.run.dir=$runs/pairs
  stamp "3/3 evaluate with the shipped weights (keypoints extracted on the fly)"
  # a run with other settings (say, of an older dfgat) is moved into $runs/eval/previous-<time>/
  $bin/dfgat-eval data=$data torch_threads=$threads other_settings=set_aside hydra.run.dir=$runs/eval
  stamp "done"
  echo "[demo] report: $runs/eval/report/report.html (also report.md and the per-pair CSV in $runs/eval)"
  exit 0
fi

train=$runs/train
stamp "1/6 synthesise all drives"
$bin/dfgat-synth data=$data hydra.run.dir=$train/synth
stamp "2/6 pairs with ICP-refined ground truth"
$bin/dfgat-pairs data=$data hydra.run.dir=$train/pairs
stamp "3/6 train the backbone from scratch"
train_once $train/backbone $bin/dfgat-train-backbone experiment=backbone_demo data=$data
backbone=$train/backbone/checkpoints/last.ckpt  # the last epoch (see scripts/train_weights.sh)
stamp "4/6 extract the keypoint cache"
$bin/dfgat-extract data=$data ckpt_path="$backbone" cache_name=demo_train torch_threads=$threads \
  hydra.run.dir=$train/extract
stamp "5/6 train the matcher"
train_once $train/matcher $bin/dfgat-train experiment=demo data=$data cache_name=demo_train \
  model/loss=superglue datamodule.num_keypoints=256 trainer.max_epochs=15
matcher=$(ls $train/matcher/checkpoints/epoch_*.ckpt | tail -1)  # the best val/f1
$bin/python -m dfgat.weights export --backbone "$backbone" --matcher "$matcher" --out $train/weights.pt --data $data \
  --commands "bash scripts/demo.sh --train"
stamp "6/6 evaluate the trained weights"
$bin/dfgat-eval data=$data weights=$train/weights.pt torch_threads=$threads other_settings=set_aside \
  hydra.run.dir=$train/eval
stamp "done"
echo "[demo] report: $train/eval/report/report.html (also report.md and the per-pair CSV in $train/eval)"
