#!/usr/bin/env bash
# experiment=joint against the two-stage recipe on the same pairs: the shipped weights
# (backbone and matcher trained apart), the joint fine-tune, the joint fine-tune with the backbone's
# batch-norm statistics frozen, and the control that trains the matcher alone (backbone frozen), each
# run EPOCHS epochs on synthetic_demo's standard train pairs from the shipped weights; then the joint
# module's test (matching, repeatability) and dfgat-eval (registration, DFGAT without ICP) on the test
# split. Resumable: finished runs and evaluations are skipped. About 15 minutes on 2 CPU cores.
#   bash bench/joint_vs_two_stage.sh [OUT (logs/joint)]
set -euo pipefail
cd "$(dirname "$0")/.."
bin=.venv/bin
out=${1:-logs/joint}
epochs=${EPOCHS:-2}
source scripts/stages.sh
mkdir -p "$out"
start=$(date +%s); stamp() { echo "[joint] $1 ($(( $(date +%s) - start )) s)"; }
stamp "data: synthetic_demo, standard pairs"
$bin/dfgat-synth data=synthetic_demo hydra.run.dir=$out/synth
$bin/dfgat-pairs data=synthetic_demo hydra.run.dir=$out/pairs
stamp "two-stage: the shipped networks under the joint module's test"
[ -f $out/two_stage/done ] || { $bin/dfgat-train experiment=joint data=synthetic_demo train=false \
  hydra.run.dir=$out/two_stage callbacks.progress_bar=null && touch $out/two_stage/done; }
declare -A settings=([joint]="" [joint_norm_frozen]="model.freeze_backbone_norm=true" [frozen]="model.train_backbone=false")
for run in joint joint_norm_frozen frozen; do
  stamp "train $run ($epochs epochs)"
  # shellcheck disable=SC2086  # an empty setting adds no argument
  train_once $out/$run $bin/dfgat-train experiment=joint data=synthetic_demo trainer.max_epochs=$epochs ${settings[$run]}
done
for run in shipped joint joint_norm_frozen frozen; do
  stamp "dfgat-eval $run"
  nets=()
  if [ $run != shipped ]; then
    ckpt=$(ls $out/$run/checkpoints/epoch_*.ckpt | tail -1)  # the best val/f1
    nets=(backbone_ckpt=$ckpt matcher_ckpt=$ckpt)
  fi
  [ -f $out/eval_$run/summary.json ] || $bin/dfgat-eval data=synthetic_demo 'methods=[dfgat]' torch_threads=1 \
    "${nets[@]}" num_keypoints=256 hydra.run.dir=$out/eval_$run
done
$bin/python - "$out" <<'PY'
import json, sys
out = sys.argv[1]
print("| run | success (%) | RTE (cm) | RRE (deg) | IR (%) | repeatability (%) | P (%) | R (%) | F1 (%) | matchable (%) |")
print("|---|---|---|---|---|---|---|---|---|---|")
for run in ("shipped", "joint", "joint_norm_frozen", "frozen"):
    m = json.load(open(f"{out}/eval_{run}/summary.json"))["methods"]["dfgat"]
    t = m["matching"]
    print(f"| {run} | {m['success']:.1f} | {m['rte_cm_mean']:.2f} | {m['rre_deg_mean']:.3f} | {m['inlier_ratio']:.1f} | "
          f"{m['repeatability']:.1f} | {t['precision']:.1f} | {t['recall']:.1f} | {t['f1']:.1f} | {t['matchable_share']:.1f} |")
PY
stamp done
