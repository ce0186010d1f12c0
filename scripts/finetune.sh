#!/usr/bin/env bash
# Fine-tune dfgat on your own drive (docs/own_sensor.md): a folder of
# consecutive scans in, fine-tuned weights and a before/after report out. Every stage resumes or is
# skipped when its output exists, so a killed run is started again with the same command.
#   bash scripts/finetune.sh SCANS DRIVE [WEIGHTS]
#     SCANS    a folder of scans (.pcd .ply .bin .npy ..., name order; or its velodyne/ folder)
#     DRIVE    a name: the import lands in data/own/DRIVE, runs in logs/finetune/DRIVE
#     WEIGHTS  the bundle to start from (default: shipped)
# Environment: POSES=file (KITTI, TUM or 4x4 rows; default: KISS-ICP odometry), PAIRS=file (your own
# ground-truth pairs instead of odometry partners), BACKBONE_EPOCHS (3), MATCHER_EPOCHS (8),
# METHODS (the baselines beside DFGAT in the "before" evaluation), TRAINER=gpu on a GPU, OVERRIDES
# (Hydra overrides for every stage, e.g. "protocol.time_split.val=[0.5,0.75]" for a short drive).
# Stages: 1 import + ICP-refined pairs split by time (protocol=own_finetune: train on the first 65 %
# of the drive, test on the last 25 %), 2 evaluation of WEIGHTS on the test part, 3 backbone
# fine-tune, 4 keypoint cache, 5 matcher fine-tune, 6 bundle, 7 evaluation of the bundle on the same
# test pairs, 8 one report of both. About 30 minutes on 2 CPU cores for a 200-scan drive.
set -euo pipefail
if [ $# -lt 2 ]; then sed -n 2,17p "$0" >&2; exit 2; fi
scans=$1; drive=$2; weights=${3:-shipped}
bin=${DFGAT_BIN:-.venv/bin}
runs=${DFGAT_RUNS:-logs/finetune/$drive}
trainer=${TRAINER:-cpu}
device=$([ "$trainer" = cpu ] && echo cpu || echo cuda)
methods=${METHODS:-fpfh_ransac,kiss_matcher}
source "$(dirname "$0")/stages.sh"
start=$(date +%s)
stamp() { echo "[finetune] $1 ($(( $(date +%s) - start )) s)"; }
# shellcheck disable=SC2206  # OVERRIDES is split into words on purpose
data=(data=own "data.drive=$drive" protocol=own_finetune ${OVERRIDES:-})
import=("data.scans=$scans")
[ -n "${POSES:-}" ] && import+=("data.poses=$POSES")
[ -n "${PAIRS:-}" ] && import+=("data.pairs=$PAIRS")
eval_weights=$([ "$weights" = shipped ] && echo null || echo "$weights")
evaluate() {  # evaluate <run folder> <weights> <methods>: the test part, every source at a random heading
  $bin/dfgat-eval "${data[@]}" split=test robustness=true "weights=$1" "methods=[$3]" \
    device=$device hydra.run.dir="$2"
}

stamp "1/8 import $scans and build the pairs (protocol=own_finetune)"
$bin/dfgat-pairs "${data[@]}" "${import[@]}" hydra.run.dir=$runs/pairs
stamp "2/8 evaluate $weights on the test part"
evaluate "$eval_weights" $runs/eval_before "$methods,dfgat"
stamp "3/8 fine-tune the backbone"
train_once $runs/backbone $bin/dfgat-train-backbone experiment=backbone_finetune "${data[@]}" \
  "init_weights=$weights" trainer=$trainer trainer.max_epochs=${BACKBONE_EPOCHS:-3} test=false
backbone=$runs/backbone/checkpoints/last.ckpt
stamp "4/8 keypoint cache of the fine-tuned backbone"
$bin/dfgat-extract "${data[@]}" 'splits=[train,val]' ckpt_path="$backbone" cache_name=finetune \
  'headings={train:2,val:1,test:1}' settings.keypoint_radius=1.5 torch_threads=1 device=$device \
  hydra.run.dir=$runs/extract
stamp "5/8 fine-tune the matcher"
train_once $runs/matcher $bin/dfgat-train experiment=finetune "${data[@]}" "init_weights=$weights" \
  trainer=$trainer trainer.max_epochs=${MATCHER_EPOCHS:-8} test=false
matcher=$(ls $runs/matcher/checkpoints/epoch_*.ckpt | tail -1)  # the best val/f1
stamp "6/8 bundle"
$bin/python -m dfgat.weights export --backbone "$backbone" --matcher "$matcher" --out $runs/weights.pt \
  --data "own_$drive (protocol own_finetune, train split)" --keypoint-radius 1.5 \
  --commands "bash scripts/finetune.sh $scans $drive $weights"
stamp "7/8 evaluate the fine-tuned weights on the same test pairs"
evaluate $runs/weights.pt $runs/eval_after dfgat
stamp "8/8 report"
$bin/dfgat-report $runs --out $runs/report --title "Fine-tuning on $drive: before and after"
stamp "done: weights $runs/weights.pt, report $runs/report/report.md"
