#!/usr/bin/env bash
# Trains the weights that ship with dfgat (src/dfgat/weights/dfgat_synthetic.pt) from scratch on the
# embedded synthetic data, street drives and indoor storeys: the transfer recipe (scripts/train_transfer.sh:
# a 0.5 m first voxel, thousands of pairs at 3-30 m). About 50 minutes of stages after the backbone's
# time budget (default 55 minutes) on 2 cores; each stage resumes or is skipped when its output exists.
#   bash scripts/train_weights.sh [OUT] [BACKBONE_MAX_TIME]
set -euo pipefail
out=${1:-src/dfgat/weights/dfgat_synthetic.pt}
bash "$(dirname "$0")/train_transfer.sh" "$out" "${2:-00:00:55:00}"
