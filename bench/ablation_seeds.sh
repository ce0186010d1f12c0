#!/usr/bin/env bash
# An ablation sweep with 3 seeds, Table 6 (losses) by default: the synthetic data and its
# standard pairs, the shipped backbone's keypoint cache (cache_name=shipped), then
# `dfgat-train -m experiment=<sweep> seed=0,1,2` (3 seeds of each setting, one job after the other) and dfgat-report, whose
# seeds table gives mean +/- std per setting and marks differences beyond 2 std. About 70 minutes on
# 2 CPU cores for the loss sweep (6-7 minutes a job). A killed sweep is started again from its first
# job; the data and the cache are reused. EXTRA: more dfgat-train overrides, e.g. a subset of the
# sweep's settings or one that is not in it (EXTRA=model/loss=gap_balanced).
#   bash bench/ablation_seeds.sh [SWEEP (ablation_loss | ablation_gat | ablation_encoder)] [OUT]
set -euo pipefail
cd "$(dirname "$0")/.."
sweep=${1:-ablation_loss}
bin=.venv/bin
out=${2:-logs/$sweep}
mkdir -p $out
start=$(date +%s); stamp() { echo "[ablation] $1 ($(( $(date +%s) - start )) s)"; }
stamp "synth + pairs (data=synthetic, protocol=standard)"
$bin/dfgat-synth data=synthetic hydra.run.dir=logs/ablation_data/synth
$bin/dfgat-pairs data=synthetic hydra.run.dir=logs/ablation_data/pairs
stamp "keypoint cache of the shipped backbone (cache_name=shipped)"
$bin/dfgat-extract data=synthetic ckpt_path=src/dfgat/weights/dfgat_synthetic.pt cache_name=shipped \
  settings.keypoint_radius=1.5 'headings={train:2,val:1,test:1}' torch_threads=1 hydra.run.dir=logs/ablation_data/extract
stamp "sweep: $sweep x 3 seeds ${EXTRA:-}"
# shellcheck disable=SC2086  # EXTRA holds several overrides
[ -f $out/sweep/done ] || { $bin/dfgat-train -m experiment=$sweep data=synthetic cache_name=shipped \
  seed=0,1,2 ${EXTRA:-} hydra.sweep.dir=$out/sweep callbacks.progress_bar=null && touch $out/sweep/done; }
stamp "report"
$bin/dfgat-report $out/sweep
stamp done
