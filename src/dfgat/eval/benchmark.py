"""The registration benchmark behind `dfgat-eval`: every method on the same scan pairs, one record
per (method, pair), summarised in the layouts of the paper's Tables 1-3.

Methods (keys of METHODS, in the tables' order) are registered BenchmarkMethod classes, one family
per module of `dfgat.eval.methods`:
- icp_identity: point-to-plane ICP started from the identity (a sanity row: it fails at 10 m).
- fpfh_ransac, fpfh_ransac_icp: Open3D FPFH (normals oriented towards the sensor) + RANSAC,
  then ICP.
- kiss_matcher: KISS-Matcher (the optional kiss-matcher package; faster-PFH, ROBIN, GNC-TLS).
- keypoints_ransac: the backbone's top keypoints, mutual nearest descriptors, RANSAC (D3Feat).
- dense_ransac, dense_robin: the backbone's dense descriptors over a deterministic sample of each
  scan, mutual nearest neighbours, RANSAC or ROBIN + GNC-TLS, the dense fine stage.
- mdgat: FPFH of the same keypoints through a matcher trained with the `mdgat` encoder.
- dfgat, dfgat_icp: the DFGAT matcher, then ICP.
Each scan is described once per pair and shared by the keypoint methods; a method's time is the sum
of the stages it uses (reading the files excluded). The pairs, their headings, the journal and the
summary files are the runner's (`dfgat.eval.runner`).

Matching metrics (Table 1) exist for the keypoint methods: their matches scored against the
ground-truth assignment of their keypoints (mutual nearest neighbours within `match_radius`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch

from dfgat.data.described_scan import DescribedScan
from dfgat.eval.methods import (
    METHOD_CLASSES,
    METHODS,
    BenchmarkMethod,
    BenchmarkSettings,
    KeypointSource,
    MethodInputs,
    PairContext,
)
from dfgat.eval.methods.learned_matcher import LearnedMatcherMethod
from dfgat.eval.records import (
    REPEATABILITY_FIELDS,
    PairRecord,
    ThresholdRecord,
    matching_values,
    pair_record,
    repeatability_values,
)
from dfgat.metrics.matching import f1_score
from dfgat.metrics.registration import feature_match_recall, mean_std
from dfgat.models.backbone import KPConvBackbone
from dfgat.pipelines.describe import DescriptionSettings, describe_scan
from dfgat.pipelines.register import DFGATRegistration

# the rows a learned matcher produces (dfgat-eval loads weights for them)
MATCHER_METHODS = tuple(name for name, cls in METHOD_CLASSES.items() if issubclass(cls, LearnedMatcherMethod))

__all__ = [
    "MATCHER_METHODS",
    "METHODS",
    "REPEATABILITY_FIELDS",
    "BackboneKeypoints",
    "BenchmarkSettings",
    "PairRecord",
    "RegistrationBenchmark",
    "ThresholdRecord",
    "matching_values",
    "pair_record",
    "record_rows",
    "repeatability_values",
    "summarise",
    "threshold_summary",
]


@dataclass
class BackboneKeypoints:
    """A backbone alone as the benchmark's keypoint source (training's real-pairs validation, before
    any matcher): its top keypoints by `settings` and their descriptors, no encoder inputs."""

    backbone: KPConvBackbone
    settings: DescriptionSettings
    device: torch.device | str = "cpu"

    def describe(
        self,
        scan_xyz: np.ndarray,
        timings: dict[str, float] | None = None,
        needs: set[str] | frozenset[str] | None = None,
        keep_dense: bool | None = None,
    ) -> DescribedScan:
        """One scan (N, 3) -> its entry (the optional arrays only when `needs` names them)."""
        return describe_scan(
            self.backbone,
            np.asarray(scan_xyz, dtype=np.float32),
            self.settings,
            self.device,
            set() if needs is None else needs,
            timings,
            keep_dense=bool(keep_dense),
        )


class RegistrationBenchmark:
    """Runs `methods` (registered names, see METHODS) on pairs. `dfgat`: the DFGAT pipeline (its
    backbone also serves the keypoint rows); `mdgat`: a pipeline whose matcher has the mdgat encoder
    (same backbone keypoints); `keypoints`: what describes the scans for the keypoint rows (default:
    the DFGAT pipeline, else the MDGAT-style one). A method that cannot run with these
    (`BenchmarkMethod.cannot_run`) is refused by name. Confidence-threshold rows gather in
    `threshold_records`."""

    def __init__(
        self,
        methods: Iterable[str],
        dfgat: DFGATRegistration | None = None,
        mdgat: DFGATRegistration | None = None,
        settings: BenchmarkSettings | None = None,
        keypoints: KeypointSource | None = None,
    ):
        self.methods = list(methods)
        unknown = [m for m in self.methods if m not in METHOD_CLASSES]
        if unknown:
            raise ValueError(f"unknown methods {unknown}: expected some of {list(METHODS)}")
        self.dfgat, self.mdgat = dfgat, mdgat
        self.pipelines = {name: p for name, p in (("dfgat", dfgat), ("mdgat", mdgat)) if p is not None}
        self.keypoints: KeypointSource | None = keypoints or dfgat or mdgat
        self.inputs = MethodInputs(frozenset(self.pipelines), keypoints=self.keypoints is not None)
        self._refuse_what_cannot_run()
        # one instance per family, in registry order: records come out in the tables' order
        families = dict.fromkeys(METHOD_CLASSES[m] for m in METHOD_CLASSES if m in self.methods)
        self.runners: list[BenchmarkMethod] = [family(self.methods) for family in families]
        self.needs = set().union(*(p.needs for p in self.pipelines.values()))
        self.keep_dense = any(p.keeps_dense for p in self.pipelines.values()) or any(
            runner.needs_dense for runner in self.runners
        )
        self.settings = settings or BenchmarkSettings()
        self.threshold_records: list[ThresholdRecord] = []

    def _refuse_what_cannot_run(self) -> None:
        """Every wanted method can run with this benchmark's inputs; else the methods by reason."""
        reasons: dict[str, list[str]] = {}
        for name in self.methods:
            reason = METHOD_CLASSES[name].cannot_run(self.inputs)
            if reason is not None:
                reasons.setdefault(reason, []).append(name)
        if reasons:
            raise ValueError(
                "; ".join(f"methods {sorted(names)} cannot run: {why}" for why, names in reasons.items())
            )

    def _describe(self, scan: np.ndarray, timings: dict[str, float]) -> DescribedScan:
        """One scan -> its keypoints with what both matchers' encoders read; adds to `timings`."""
        assert self.keypoints is not None  # a keypoint method can run
        stage: dict[str, float] = {}
        entry = self.keypoints.describe(scan, stage, needs=self.needs, keep_dense=self.keep_dense)
        for key, value in stage.items():
            timings[key] = timings.get(key, 0.0) + value
        return entry

    def evaluate_pair(
        self,
        src_scan: np.ndarray,
        ref_scan: np.ndarray,
        transform_gt: np.ndarray,
        sequence: int = -1,
        src_frame: int = -1,
        ref_frame: int = -1,
    ) -> list[PairRecord]:
        """Two scans (N, 3), (M, 3) and the src -> ref ground truth (4, 4) -> one record per method."""
        ids = (sequence, src_frame, ref_frame)
        pair = PairContext(
            src_scan, ref_scan, transform_gt, ids, self.settings, self.pipelines, self.keypoints
        )
        records: list[PairRecord] = []
        for runner in self.runners:
            # described when the first keypoint method comes, so a pair without one never runs the
            # backbone; every keypoint method shares these keypoints, so their repeatability too
            if runner.needs_keypoints and pair.src_entry is None:
                pair.src_entry = self._describe(src_scan, pair.describe_timings)
                pair.ref_entry = self._describe(ref_scan, pair.describe_timings)
                pair.repeatability = repeatability_values(
                    pair.src_entry.xyz, pair.ref_entry.xyz, transform_gt
                )
            records += runner.run(pair)
        self.threshold_records += pair.threshold_records
        return records


def summarise(records: Sequence[PairRecord], min_positive_share: float = 0.0) -> dict[str, dict[str, Any]]:
    """Per method, in percent where a rate: Table 1 (matching P/A/R/F1 from pair-averaged P and R over
    the pairs whose matchable share is at least `min_positive_share`, with that share's mean),
    Table 2 (failure rate, inlier ratio, feature-match recall = pairs with inlier ratio >= 5 %),
    Table 3 (RTE cm and RRE degrees, mean and std over the successful pairs and over all, success)."""
    summary: dict[str, dict[str, Any]] = {}
    for method in [m for m in METHODS if any(r.method == m for r in records)]:
        rows = [r for r in records if r.method == method]
        ok = [r for r in rows if r.success]
        success = 100.0 * len(ok) / len(rows)
        entry: dict[str, Any] = {"label": METHODS[method], "pairs": len(rows), "success": success}
        entry["failure_rate"] = 100.0 - success
        ratios = [r.inlier_ratio for r in rows if not math.isnan(r.inlier_ratio)]
        entry["inlier_ratio"] = 100.0 * float(np.mean(ratios)) if ratios else math.nan
        entry["feature_match_recall"] = 100.0 * feature_match_recall(ratios) if ratios else math.nan
        for name, subset, suffix in (
            ("rte_cm", ok, ""),
            ("rre_deg", ok, ""),
            ("rte_cm", rows, "_all"),
            ("rre_deg", rows, "_all"),
        ):
            mean, std = mean_std([getattr(r, name) for r in subset])
            entry[f"{name}_mean{suffix}"], entry[f"{name}_std{suffix}"] = mean, std
            values = [getattr(r, name) for r in subset if not math.isnan(getattr(r, name))]
            entry[f"{name}_median{suffix}"] = float(np.median(values)) if values else math.nan
        scored = [
            x for x in rows if not math.isnan(x.precision) and not x.matchable_share < min_positive_share
        ]
        if scored:
            p, a, r, share = (
                float(np.mean([getattr(x, key) for x in scored]))
                for key in ("precision", "accuracy", "recall", "matchable_share")
            )
            f1 = float(f1_score(torch.tensor(p), torch.tensor(r)))
            entry["matching"] = {
                "precision": 100 * p,
                "accuracy": 100 * a,
                "recall": 100 * r,
                "f1": 100 * f1,
                "matchable_share": 100 * share,
                "pairs": len(scored),
            }
        else:
            entry["matching"] = None
        for key in REPEATABILITY_FIELDS:
            values = [getattr(r, key) for r in rows if not math.isnan(getattr(r, key))]
            entry[key] = 100.0 * float(np.mean(values)) if values else math.nan
        entry["matches_mean"] = float(np.mean([r.num_matches for r in rows]))
        entry["time_s_mean"] = float(np.mean([r.time_s for r in rows]))
        summary[method] = entry
    return summary


def threshold_summary(records: Sequence[ThresholdRecord]) -> list[dict[str, float | str]]:
    """Pair-averaged precision, recall and F1 (percent) per (method, threshold)."""
    out = []
    keys = sorted({(r.method, r.threshold) for r in records}, key=lambda k: (list(METHODS).index(k[0]), k[1]))
    for method, threshold in keys:
        rows = [r for r in records if r.method == method and r.threshold == threshold]
        p, r = float(np.mean([x.precision for x in rows])), float(np.mean([x.recall for x in rows]))
        f1 = float(f1_score(torch.tensor(p), torch.tensor(r)))
        out.append(
            {
                "method": method,
                "threshold": threshold,
                "precision": 100 * p,
                "recall": 100 * r,
                "f1": 100 * f1,
            }
        )
    return out


def record_rows(records: Sequence[PairRecord]) -> list[dict[str, Any]]:
    """Records -> flat dicts for pairs.csv (stage timings as time_<stage>_s columns)."""
    rows = []
    for item in records:
        row = asdict(item)
        timings = row.pop("timings")
        row["success"] = int(row["success"])
        row.update({f"time_{k}_s": v for k, v in timings.items()})
        rows.append(row)
    return rows
