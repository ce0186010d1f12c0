"""Per method of dfgat-eval run folders: pairs, success, median seconds, median RTE / RRE of the
successful pairs, success per set (sequence), and the median seconds of every stage (pairs.csv's
time_<stage>_s columns).

    python bench/eval_pairs_summary.py logs/speed/dev_s2000_all logs/speed/dev_s5000
"""

from __future__ import annotations

import csv
import statistics
import sys
from pathlib import Path


def summarise(folder: Path) -> None:
    found = sorted(folder.glob("**/pairs.csv"))
    if not found:
        print(f"{folder}: no pairs.csv")
        return
    by_method: dict[str, list[dict[str, str]]] = {}
    for row in csv.DictReader(found[0].open()):
        by_method.setdefault(row["method"], []).append(row)
    for method, rows in by_method.items():
        ok = [r for r in rows if r["success"] == "1"]
        per_set: dict[str, list[bool]] = {}
        for r in rows:
            per_set.setdefault(r["sequence"], []).append(r["success"] == "1")
        sets = " ".join(f"{k}:{100 * sum(v) / len(v):.0f}" for k, v in per_set.items())
        errors = (
            f"RTE {statistics.median(float(r['rte_cm']) for r in ok):.2f} cm "
            f"RRE {statistics.median(float(r['rre_deg']) for r in ok):.3f} deg"
            if ok
            else "no success"
        )
        print(
            f"{folder.name} {method}: {len(rows)} pairs, success {100 * len(ok) / len(rows):.1f} %, median "
            f"{statistics.median(float(r['time_s']) for r in rows):.3f} s, {errors}; per set {sets}"
        )
        stages = {
            column[5:-2]: statistics.median(float(r[column]) for r in rows if r[column])
            for column in rows[0]
            if column.startswith("time_") and column != "time_s" and any(r[column] for r in rows)
        }
        print("    stages (median s): " + ", ".join(f"{k} {v:.3f}" for k, v in stages.items()))


if __name__ == "__main__":
    for argument in sys.argv[1:]:
        summarise(Path(argument))
