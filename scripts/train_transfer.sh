#!/usr/bin/env bash
# The transfer recipe (real transfer): the backbone on a 0.5 m first voxel, trained on the
# many 3-30 m pairs of a transfer protocol; keypoint cache; matcher; one bundle. Every stage resumes
# or is skipped when its output exists.
#   bash scripts/train_transfer.sh [OUT] [BACKBONE_MAX_TIME]     # e.g. 00:01:10:00 (DD:HH:MM:SS)
# The data mix is a choice (environment):
#   MIX=mixed    (default; the shipped weights) data=synthetic_mixed sensor=mixed, protocol=transfer:
#                11 street drives of five sensors, 592 train pairs, 12 matcher epochs
#   MIX=indoor   the candidate: data=synthetic_indoor_mix sensor=randomized_indoor,
#                protocol=transfer: 22 domain-randomised street drives and 8 indoor storeys,
#                2,524 train pairs, 10 matcher epochs (run folders under logs/transfer_indoor)
#   TRAINER=gpu  the same recipe on a GPU (conf/trainer/gpu.yaml: bf16); give a longer BACKBONE_MAX_TIME
#                or more epochs there, e.g. MIX=indoor TRAINER=gpu bash scripts/train_transfer.sh OUT 00:02:00:00
set -euo pipefail
out=${1:-logs/transfer/dfgat_transfer.pt}
max_time=${2:-00:01:10:00}
bin=${DFGAT_BIN:-.venv/bin}
case "${MIX:-mixed}" in
  mixed) data=synthetic_mixed; sensor=mixed; protocol=transfer; epochs=12; default_runs=logs/transfer ;;
  indoor) data=synthetic_indoor_mix; sensor=randomized_indoor; protocol=transfer; epochs=10
          default_runs=logs/transfer_indoor ;;
  *) echo "MIX=${MIX}: expected mixed or indoor" >&2; exit 2 ;;
esac
runs=${DFGAT_RUNS:-$default_runs}  # run folders (resume from here)
threads=${TORCH_THREADS:-1}
trainer=${TRAINER:-cpu}
device=$([ "$trainer" = cpu ] && echo cpu || echo cuda)
source "$(dirname "$0")/stages.sh"
start=$(date +%s)
stamp() { echo "[transfer] $1 ($(( $(date +%s) - start )) s)"; }

stamp "1/6 synthesise the drives ($data, sensor=$sensor)"
$bin/dfgat-synth data=$data sensor=$sensor hydra.run.dir=$runs/synth
stamp "2/6 pairs: $protocol (train, val)"
$bin/dfgat-pairs data=$data protocol=$protocol 'splits=[train,val]' hydra.run.dir=$runs/pairs_transfer
stamp "3/6 backbone (max_time $max_time)"
train_once $runs/backbone $bin/dfgat-train-backbone experiment=backbone_transfer data=$data \
  protocol=$protocol trainer=$trainer +trainer.max_time=$max_time test=false
backbone=$runs/backbone/checkpoints/last.ckpt  # the true last step (LastCheckpoint)
stamp "4/6 keypoint cache"
# two headings per train frame (the matcher trains on random heading pairs), one per val frame:
# about 15 minutes here for the mixed data, 70 for the indoor mix
$bin/dfgat-extract data=$data protocol=$protocol 'splits=[train,val]' ckpt_path="$backbone" \
  cache_name=transfer 'headings={train:2,val:1,test:1}' settings.keypoint_radius=1.5 \
  torch_threads=$threads device=$device hydra.run.dir=$runs/extract
stamp "5/6 matcher"
train_once $runs/matcher $bin/dfgat-train experiment=demo data=$data protocol=$protocol \
  cache_name=transfer model/loss=superglue datamodule.num_keypoints=256 trainer=$trainer \
  trainer.max_epochs=$epochs test=false
matcher=$(ls $runs/matcher/checkpoints/epoch_*.ckpt | tail -1)  # the best val/f1
stamp "6/6 bundle"
$bin/python -m dfgat.weights export --backbone "$backbone" --matcher "$matcher" --out "$out" \
  --data "$data" --commands "MIX=${MIX:-mixed} bash scripts/train_transfer.sh" --keypoint-radius 1.5
stamp "done: $out"
