#!/usr/bin/env bash
# Table 1 (matching) of the shipped weights under the paper's protocol (MDGAT's pairs: one random
# partner within 0-11 m per frame of the test sequence; ground-truth rule mdgat with its 10 %
# positive-share filter) and under the mutual rule on the same pairs; synthetic_demo sequence 10.
# About 6 minutes on 2 CPU cores. Resumable: a finished evaluation is skipped.
#   bash bench/table1_protocols.sh [OUT (logs/table1)]
set -euo pipefail
cd "$(dirname "$0")/.."
bin=.venv/bin
out=${1:-logs/table1}
$bin/dfgat-synth data=synthetic_demo 'data.sequences=[10]' hydra.run.dir=$out/synth
$bin/dfgat-pairs data=synthetic_demo protocol=mdgat 'splits=[test]' hydra.run.dir=$out/pairs
for gt in mdgat mutual; do
  [ -f $out/eval_$gt/summary.json ] || $bin/dfgat-eval data=synthetic_demo protocol=mdgat ground_truth=$gt \
    'methods=[dfgat]' torch_threads=1 hydra.run.dir=$out/eval_$gt
done
