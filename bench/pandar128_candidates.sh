#!/bin/bash
# Issue 31, acceptance 4: on synthetic 128-beam drives (sensor=pandar128; the standard test drives 08
# and 09 scanned again by the Pandar128 preset, 42 test pairs), sources at random headings, the default
# (union candidates, 2,000-point dense sample) against `candidates=dense` with the large budget (the
# 5,000-point dense sample of before 2026-12-24, 50,000 RANSAC hypotheses). Timings: run with nothing
# else on the machine.
#   bash bench/pandar128_candidates.sh                      # standard
#   PROTOCOL=transfer bash bench/pandar128_candidates.sh
set -euo pipefail
cd "$(dirname "$0")/.."
protocol=${PROTOCOL:-standard}
pairs=$([ "$protocol" = standard ] && echo null || echo 40)
data=(data=synthetic data.name=synthetic_p128 data.root=data/synthetic_p128 "data.sequences=[8,9]"
  "data.splits.test=[8,9]" "data.splits.train=[]" "data.splits.val=[]")
.venv/bin/dfgat-synth "${data[@]}" sensor=pandar128 birds_eye_png=false hydra.run.dir=logs/speed/p128_synth > logs/speed/p128_synth.log 2>&1
.venv/bin/dfgat-pairs "${data[@]}" protocol=$protocol hydra.run.dir=logs/speed/p128_pairs_$protocol \
  > logs/speed/p128_pairs_$protocol.log 2>&1
for run in "default" "dense candidates=dense dense.samples=5000 ransac_iterations=50000"; do
  name=${run%% *}; overrides=${run#"$name"}
  # shellcheck disable=SC2086
  OMP_NUM_THREADS=2 .venv/bin/dfgat-eval "${data[@]}" protocol=$protocol num_pairs=$pairs robustness=true \
    'methods=[dfgat]' $overrides hydra.run.dir=logs/speed/p128_${protocol}_$name > logs/speed/p128_${protocol}_$name.log 2>&1
done
.venv/bin/python bench/eval_pairs_summary.py logs/speed/p128_${protocol}_default logs/speed/p128_${protocol}_dense
