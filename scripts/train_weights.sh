#!/usr/bin/env bash
# Trains the weights that ship with dfgat (src/dfgat/weights/dfgat_synthetic.pt) from scratch on the
# embedded mixed-sensor synthetic data: the transfer recipe (scripts/train_transfer.sh: a 0.5 m first
# voxel, 592 pairs at 3-30 m). About 40 minutes of stages after the backbone's time budget (default
# 65 minutes) on 2 cores; each stage resumes or is skipped when its output exists.
#   bash scripts/train_weights.sh [OUT] [BACKBONE_MAX_TIME]
set -euo pipefail
out=${1:-src/dfgat/weights/dfgat_synthetic.pt}
MIX=mixed bash "$(dirname "$0")/train_transfer.sh" "$out" "${2:-00:01:05:00}"
