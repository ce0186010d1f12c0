#!/bin/bash
# Issue 31, acceptance 2: the default on small scans (the synthetic own drives of the new sensor
# kinds: solid-state indoor walk, rosette indoor walk, rosette street drive; built by
# bench/own_sensor_finetune.sh) beside FPFH + RANSAC and KISS-Matcher, sources at random headings,
# 20 test pairs a drive. Timings: run with nothing else on the machine.
#   bash bench/small_scans_speed.sh && python bench/eval_pairs_summary.py logs/speed/small_*
set -euo pipefail
cd "$(dirname "$0")/.."
for drive in solid_state_indoor rosette_indoor rosette_drive; do
  OMP_NUM_THREADS=2 .venv/bin/dfgat-eval data=own data.drive=$drive protocol=own_finetune split=test robustness=true \
    num_pairs=20 'methods=[fpfh_ransac,kiss_matcher,dfgat]' hydra.run.dir=logs/speed/small_$drive > logs/speed/small_$drive.log 2>&1
done
.venv/bin/python bench/eval_pairs_summary.py logs/speed/small_*
