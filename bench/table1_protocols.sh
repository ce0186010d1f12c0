#!/usr/bin/env bash
# Table 1 (matching) and the registration figures of a weights bundle (default: the shipped one) on
# synthetic_demo, as the matcher's targets read them: the paper's protocol (MDGAT's pairs, one random
# partner within 0-11 m per frame of sequence 10; ground-truth rule mdgat with its 10 % positive-share
# filter), the mutual rule on the same pairs, and the standard test split (sequences 08-10, mutual
# rule, registration success / RTE / RRE of DFGAT without ICP). About 8 minutes on 2 CPU cores.
# Resumable: a finished evaluation is skipped.
#   bash bench/table1_protocols.sh [OUT (logs/table1)]
#   WEIGHTS=logs/candidate.pt bash bench/table1_protocols.sh logs/table1_candidate
set -euo pipefail
cd "$(dirname "$0")/.."
bin=.venv/bin
out=${1:-logs/table1}
weights=()
[ -n "${WEIGHTS:-}" ] && weights=(weights="$WEIGHTS")
$bin/dfgat-synth data=synthetic_demo 'data.sequences=[8,9,10]' hydra.run.dir=$out/synth
$bin/dfgat-pairs data=synthetic_demo protocol=mdgat 'splits=[test]' hydra.run.dir=$out/pairs
$bin/dfgat-pairs data=synthetic_demo protocol=standard 'splits=[test]' hydra.run.dir=$out/pairs_standard
for gt in mdgat mutual; do
  [ -f $out/eval_$gt/summary.json ] || $bin/dfgat-eval data=synthetic_demo protocol=mdgat ground_truth=$gt \
    'methods=[dfgat]' torch_threads=1 "${weights[@]}" hydra.run.dir=$out/eval_$gt
done
[ -f $out/eval_standard/summary.json ] || $bin/dfgat-eval data=synthetic_demo protocol=standard \
  'methods=[dfgat]' torch_threads=1 "${weights[@]}" hydra.run.dir=$out/eval_standard
$bin/python - "$out" <<'PY'
import json, sys
out = sys.argv[1]
print("| protocol / rule | pairs | P (%) | A (%) | R (%) | F1 (%) | matchable (%) | success (%) | RTE (cm) | RRE (deg) |")
print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
for run, label in (("eval_mdgat", "mdgat / mdgat"), ("eval_mutual", "mdgat / mutual"), ("eval_standard", "standard / mutual")):
    m = json.load(open(f"{out}/{run}/summary.json"))["methods"]["dfgat"]
    t = m["matching"]
    print(f"| {label} | {t['pairs']} | {t['precision']:.1f} | {t['accuracy']:.1f} | {t['recall']:.1f} | {t['f1']:.1f} | "
          f"{t['matchable_share']:.1f} | {m['success']:.1f} | {m['rte_cm_mean']:.2f} | {m['rre_deg_mean']:.3f} |")
PY
