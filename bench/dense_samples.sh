#!/bin/bash
# The dense sample size (dense.samples) of DFGAT's pose stage: chosen on synthetic pairs, checked on
# the real dev drives in one quiet block (pause every other job first: timings beside a training
# are meaningless). Run folders under logs/speed/; summaries by bench/eval_pairs_summary.py.
#   bash bench/dense_samples.sh synthetic    # campaign val (120 pairs, turned) and the standard test split
#   bash bench/dense_samples.sh dev          # the 64 dev pairs turned, with FPFH + RANSAC and KISS-Matcher beside
set -euo pipefail
cd "$(dirname "$0")/.."
mkdir -p logs/speed
case "${1:-synthetic}" in
  synthetic)
    for n in 5000 3000 2000; do
      OMP_NUM_THREADS=1 .venv/bin/dfgat-eval data=synthetic_campaign protocol=campaign split=val num_pairs=120 \
        robustness=true 'methods=[dfgat]' dense.samples=$n torch_threads=1 hydra.run.dir=logs/speed/samples_$n
      for turned in false true; do
        OMP_NUM_THREADS=1 .venv/bin/dfgat-eval robustness=$turned 'methods=[dfgat]' dense.samples=$n torch_threads=1 \
          hydra.run.dir=logs/speed/synth_${n}_$turned
      done
    done
    .venv/bin/python bench/eval_pairs_summary.py logs/speed/samples_* logs/speed/synth_* ;;
  dev)
    run() { OMP_NUM_THREADS=2 .venv/bin/dfgat-eval data=real_dev data.max_pairs_per_set=20 robustness=true "methods=$2" \
      dense.samples=$1 hydra.run.dir=logs/speed/dev_$3; }
    run 2000 '[fpfh_ransac,kiss_matcher,dfgat]' s2000_all
    run 5000 '[dfgat]' s5000
    run 3000 '[dfgat]' s3000
    .venv/bin/python bench/eval_pairs_summary.py logs/speed/dev_s2000_all logs/speed/dev_s5000 logs/speed/dev_s3000 ;;
  *) echo "usage: bash bench/dense_samples.sh synthetic|dev" >&2; exit 2 ;;
esac
