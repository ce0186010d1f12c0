#!/bin/bash
# Issue 31, acceptance 3: `dfgat-register --drive` on a 64-beam synthetic drive of 100 keyframes
# (every 3rd scan of the standard test drive 08, about 2.4 m apart), the keyframes a second it
# prints, and its poses against a baseline tree's on the same folder (nothing else running: pause
# other jobs first).
#   bash bench/drive_speed.sh                                   # this tree alone
#   bash bench/drive_speed.sh logs/bench/worktrees/c4b5fd3      # and a worktree of the baseline commit
# Needs the synthetic dataset (dfgat-synth). Outputs under logs/speed/drive_{new,base}.
set -euo pipefail
cd "$(dirname "$0")/.."
base=${1:-}
drive=data/drives/speed64
mkdir -p "$drive" logs/speed
for frame in $(seq 0 3 297); do
  printf -v name "%06d.bin" "$frame"
  ln -sf "$PWD/data/synthetic/sequences/08/velodyne/$name" "$drive/$name"
done
run() {  # run NAME PYTHONPATH
  rm -rf "logs/speed/drive_$1"
  PYTHONPATH=$2 OMP_NUM_THREADS=2 .venv/bin/python -m dfgat.cli.register --drive "$drive" --out "logs/speed/drive_$1" \
    2>&1 | grep -a "posed in" | tail -1 || true
}
echo "this tree: $(run new "$PWD/src")"
if [ -n "$base" ]; then
  echo "baseline $(git -C "$base" rev-parse --short HEAD): $(run base "$PWD/$base/src")"
  .venv/bin/python - <<'PY'
import numpy as np
from dfgat.geometry.se3 import pose_difference
def load(name):
    rows = np.loadtxt(f"logs/speed/drive_{name}/poses_kitti.txt").reshape(-1, 3, 4)
    return np.concatenate([rows, np.tile([[[0, 0, 0, 1.0]]], (len(rows), 1, 1))], axis=1)
new, base = load("new"), load("base")
gaps = np.array([pose_difference(a, b) for a, b in zip(new, base)])
print(f"poses against the baseline's: at most {100 * gaps[:, 0].max():.2f} cm and {gaps[:, 1].max():.3f} deg apart")
PY
fi
