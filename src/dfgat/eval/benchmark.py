"""The registration benchmark behind `dfgat-eval`: every method on the same scan pairs, one record
per (method, pair), summarised in the layouts of the paper's Tables 1-3.

Methods (keys of METHODS):
- icp_identity: point-to-plane ICP started from the identity (a sanity row: it fails at 10 m).
- fpfh_ransac, fpfh_ransac_icp: Open3D FPFH (normals oriented towards the sensor) + RANSAC
  (REFERENCE 6), then ICP.
- kiss_matcher: KISS-Matcher (the optional kiss-matcher package; faster-PFH, ROBIN, GNC-TLS).
- keypoints_ransac: the backbone's top keypoints, mutual nearest descriptors, RANSAC (D3Feat).
- mdgat: FPFH of the same keypoints through a matcher trained with the `mdgat` encoder.
- dfgat, dfgat_icp: the DFGAT matcher, then ICP.
Each scan is described once per pair and shared by the keypoint methods; a method's time is the sum
of the stages it uses (reading the files excluded).

Matching metrics (Table 1) exist for the keypoint methods: their matches scored against the
ground-truth assignment of their keypoints (mutual nearest neighbours within `match_radius`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import torch

from dfgat.data.keypoint_cache import CacheEntry
from dfgat.data.transforms import PairAugmentation
from dfgat.geometry.features import fpfh_features
from dfgat.geometry.kiss_matcher import kiss_matcher_register
from dfgat.geometry.registration import ransac_on_features, voxel_downsample
from dfgat.geometry.se3 import invert
from dfgat.metrics.keypoints import RANGE_BINS_M, keypoint_repeatability, repeatability_by_range
from dfgat.metrics.matching import f1_score, matching_scores
from dfgat.metrics.registration import feature_match_recall, matched_inlier_ratio, mean_std, pose_error
from dfgat.models.assignment import extract_matches, ground_truth_assignment
from dfgat.pipelines.extract import entry_from_scan
from dfgat.pipelines.keypoint_registration import descriptor_matches, match_and_register
from dfgat.pipelines.poses import RegistrationResult, refine_with_icp
from dfgat.pipelines.register import DFGATRegistration, MatchSet

METHODS = {
    "icp_identity": "ICP from identity",
    "fpfh_ransac": "FPFH + RANSAC",
    "fpfh_ransac_icp": "FPFH + RANSAC + ICP",
    "kiss_matcher": "KISS-Matcher",
    "keypoints_ransac": "Backbone keypoints + RANSAC",
    "mdgat": "MDGAT-style (FPFH + GAT)",
    "dfgat": "DFGAT",
    "dfgat_icp": "DFGAT + ICP",
}
MATCHER_METHODS = ("mdgat", "dfgat", "dfgat_icp")


@dataclass
class BenchmarkSettings:
    voxel_size: float = 0.3
    fpfh_iterations: int = 100_000
    keypoint_ransac_distance: float | None = None  # None: 2 voxels of the backbone's grid (0.6 m at 0.3 m)
    keypoint_ransac_iterations: int = 50_000
    icp_distance: float = 0.6
    icp_iterations: int = 50
    match_radius: float = 0.5  # ground truth of the matching metrics (MDGAT)
    inlier_radius: float = 1.0  # inlier ratio (GeoTransformer on KITTI)
    thresholds: Sequence[float] = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5)
    seed: int = 0


@dataclass
class PairRecord:
    """One method on one pair. Errors in cm and degrees; matching values are fractions (nan when the
    method has no keypoint matches); time_s sums the method's stages."""

    method: str
    sequence: int
    src_frame: int
    ref_frame: int
    rte_cm: float
    rre_deg: float
    success: bool
    num_matches: int
    inlier_ratio: float = math.nan
    precision: float = math.nan
    accuracy: float = math.nan
    recall: float = math.nan
    f1: float = math.nan
    # keypoint repeatability (one-way at 0.5 m, mutual, and one-way per range bin of RANGE_BINS_M)
    repeatability: float = math.nan
    repeatability_mutual: float = math.nan
    repeatability_0_10m: float = math.nan
    repeatability_10_20m: float = math.nan
    repeatability_20m: float = math.nan
    time_s: float = 0.0
    timings: dict[str, float] = field(default_factory=dict)


@dataclass
class ThresholdRecord:
    method: str
    threshold: float
    precision: float
    recall: float


def random_heading(seed: int, sequence: int, frame: int, roll_pitch_deg: float = 2.0) -> np.ndarray:
    """(4, 4): a seeded turn about the sensor, yaw over the full circle, roll and pitch of up to
    `roll_pitch_deg` (the robustness setting: loop closures, not only consecutive driving)."""
    turn = PairAugmentation(yaw_range_deg=180.0, roll_pitch_range_deg=roll_pitch_deg)
    return turn.random_rotation(np.random.default_rng([seed, 7919, sequence, frame]))


def pair_record(
    method: str,
    ids: tuple[int, int, int],
    result: RegistrationResult,
    transform_gt: np.ndarray,
    **values: Any,
) -> PairRecord:
    """One method's result on the pair `ids` (sequence, src_frame, ref_frame) against the src -> ref
    ground truth (4, 4): errors, success and unit by `dfgat.metrics.registration.pose_error`."""
    error = pose_error(result.transformation, transform_gt)
    return PairRecord(
        method,
        *ids,
        rte_cm=error.rte_cm,
        rre_deg=error.rre_deg,
        success=error.success,
        num_matches=int(result.num_matches),
        time_s=float(sum(result.timings.values())),
        timings=dict(result.timings),
        **values,
    )


def matching_values(
    src_keypoints: np.ndarray,
    ref_keypoints: np.ndarray,
    matches: np.ndarray,
    transform_gt: np.ndarray,
    match_radius: float,
) -> tuple[float, float, float]:
    """Keypoints (M, 3), (N, 3), matches (P, 2) src -> ref indices -> (precision, accuracy, recall)."""
    q = torch.from_numpy(np.asarray(src_keypoints, dtype=np.float32))[None]
    s = torch.from_numpy(np.asarray(ref_keypoints, dtype=np.float32))[None]
    gt_rows, _ = ground_truth_assignment(
        q, s, torch.from_numpy(transform_gt.astype(np.float32))[None], match_radius
    )
    predicted = torch.full((1, len(src_keypoints)), -1, dtype=torch.long)
    if len(matches):
        predicted[0, torch.from_numpy(matches[:, 0])] = torch.from_numpy(matches[:, 1])
    precision, accuracy, recall = matching_scores(predicted, gt_rows, len(ref_keypoints))
    return float(precision[0]), float(accuracy[0]), float(recall[0])


REPEATABILITY_FIELDS = (
    "repeatability",
    "repeatability_mutual",
    "repeatability_0_10m",
    "repeatability_10_20m",
    "repeatability_20m",
)


def repeatability_values(
    src_kp: np.ndarray, ref_kp: np.ndarray, transform_gt: np.ndarray
) -> dict[str, float]:
    """The repeatability fields of a PairRecord for keypoints (M, 3), (N, 3) and the src -> ref truth."""
    values = [
        keypoint_repeatability(src_kp, ref_kp, transform_gt),
        keypoint_repeatability(src_kp, ref_kp, transform_gt, mutual=True),
        *repeatability_by_range(src_kp, ref_kp, transform_gt, bins=RANGE_BINS_M),
    ]
    return dict(zip(REPEATABILITY_FIELDS, values))


class RegistrationBenchmark:
    """Runs `methods` on pairs. `dfgat`: the DFGAT pipeline (its backbone also serves the keypoint
    rows); `mdgat`: a pipeline whose matcher has the mdgat encoder (same backbone keypoints)."""

    def __init__(
        self,
        methods: Iterable[str],
        dfgat: DFGATRegistration | None = None,
        mdgat: DFGATRegistration | None = None,
        settings: BenchmarkSettings | None = None,
    ):
        self.methods = list(methods)
        unknown = [m for m in self.methods if m not in METHODS]
        if unknown:
            raise ValueError(f"unknown methods {unknown}: expected some of {list(METHODS)}")
        needs_backbone = {"keypoints_ransac", "dfgat", "dfgat_icp"} & set(self.methods)
        if needs_backbone and dfgat is None:
            raise ValueError(f"methods {sorted(needs_backbone)} need DFGAT weights")
        if "mdgat" in self.methods and mdgat is None:
            raise ValueError("method 'mdgat' needs a matcher trained with model/encoder=mdgat (mdgat_ckpt)")
        self.dfgat, self.mdgat = dfgat, mdgat
        self.needs = set().union(*(p.needs for p in (dfgat, mdgat) if p is not None))
        self.keep_dense = any(p.keeps_dense for p in (dfgat, mdgat) if p is not None)
        self.settings = settings or BenchmarkSettings()
        self.threshold_records: list[ThresholdRecord] = []

    def _describe(self, scan: np.ndarray, timings: dict[str, float]) -> CacheEntry:
        """One scan -> its keypoints with what both matchers' encoders read; adds to `timings`."""
        pipeline = self.dfgat or self.mdgat
        assert pipeline is not None
        stage: dict[str, float] = {}
        entry = entry_from_scan(
            pipeline.backbone,
            np.asarray(scan, dtype=np.float32),
            pipeline.settings,
            pipeline.device,
            self.needs,
            stage,
            keep_dense=self.keep_dense,
        )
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
        cfg = self.settings
        ids = (sequence, src_frame, ref_frame)
        records: list[PairRecord] = []

        def record(method: str, result: RegistrationResult, **values: Any) -> None:
            records.append(pair_record(method, ids, result, transform_gt, **values))

        def refine(result: RegistrationResult) -> RegistrationResult:
            return refine_with_icp(
                result, src_scan, ref_scan, cfg.voxel_size, cfg.icp_distance, cfg.icp_iterations
            )

        if "icp_identity" in self.methods:
            record("icp_identity", refine(RegistrationResult(np.eye(4), 0.0, 0.0, 0)))

        if {"fpfh_ransac", "fpfh_ransac_icp"} & set(self.methods):
            start = time.perf_counter()
            downs = [voxel_downsample(scan, cfg.voxel_size) for scan in (src_scan, ref_scan)]
            features = [fpfh_features(down, cfg.voxel_size) for down in downs]
            describe_s = time.perf_counter() - start
            start = time.perf_counter()
            ransac = ransac_on_features(*downs, *features, cfg.voxel_size, cfg.fpfh_iterations, seed=cfg.seed)
            result = RegistrationResult(
                ransac.transformation,
                ransac.fitness,
                ransac.inlier_rmse,
                ransac.num_correspondences,
                {"fpfh": describe_s, "ransac": time.perf_counter() - start},
            )
            # Table 2's inlier ratio: the mutual FPFH matches RANSAC chooses from (not timed)
            mutual, _ = descriptor_matches(*features)
            ratio = matched_inlier_ratio(*downs, mutual, transform_gt, cfg.inlier_radius)
            if "fpfh_ransac" in self.methods:
                record("fpfh_ransac", result, inlier_ratio=ratio)
            if "fpfh_ransac_icp" in self.methods:
                record("fpfh_ransac_icp", refine(result), inlier_ratio=ratio)

        if "kiss_matcher" in self.methods:
            start = time.perf_counter()
            transform, inliers = kiss_matcher_register(src_scan, ref_scan, cfg.voxel_size)
            timings = {"kiss_matcher": time.perf_counter() - start}
            record("kiss_matcher", RegistrationResult(transform, 0.0, 0.0, inliers, timings))

        keypoint_methods = {"keypoints_ransac", "mdgat", "dfgat", "dfgat_icp"} & set(self.methods)
        if not keypoint_methods:
            return records
        describe_timings: dict[str, float] = {}
        src_entry = self._describe(src_scan, describe_timings)
        ref_entry = self._describe(ref_scan, describe_timings)
        # every keypoint method shares these keypoints, so their repeatability once per pair
        repeatability = repeatability_values(src_entry.xyz, ref_entry.xyz, transform_gt)

        if "keypoints_ransac" in self.methods:
            start = time.perf_counter()
            keypoints = match_and_register(
                src_entry.xyz,
                src_entry.descriptors,
                ref_entry.xyz,
                ref_entry.descriptors,
                ransac_distance=cfg.keypoint_ransac_distance or 2.0 * self.dfgat.backbone.first_voxel_size,
                ransac_iterations=cfg.keypoint_ransac_iterations,
                seed=cfg.seed,
            )
            timings = {**describe_timings, "match_and_ransac": time.perf_counter() - start}
            result = RegistrationResult(
                keypoints.transform, keypoints.fitness, keypoints.inlier_rmse, keypoints.num_matches, timings
            )
            matching = self._matching(src_entry.xyz, ref_entry.xyz, keypoints.mutual, transform_gt)
            record("keypoints_ransac", result, **matching, **repeatability)

        for method, pipeline in (("mdgat", self.mdgat), ("dfgat", self.dfgat)):
            wanted = {method} | ({"dfgat_icp"} if method == "dfgat" else set())
            if not wanted & set(self.methods) or pipeline is None:
                continue
            matches = pipeline.match(src_entry, ref_entry)
            result = pipeline.pose(matches, src_entry, ref_entry)
            result.timings = {**describe_timings, **matches.timings, **result.timings}
            values = self._matching(
                matches.src_keypoints, matches.ref_keypoints, matches.mutual, transform_gt
            )
            self._thresholds(method, matches, transform_gt)
            if method in self.methods:
                record(method, result, **values, **repeatability)
            if method == "dfgat" and "dfgat_icp" in self.methods:
                record("dfgat_icp", refine(result), **values, **repeatability)
        return records

    def _matching(
        self, src_kp: np.ndarray, ref_kp: np.ndarray, matches: np.ndarray, transform_gt: np.ndarray
    ) -> dict[str, float]:
        precision, accuracy, recall = matching_values(
            src_kp, ref_kp, matches, transform_gt, self.settings.match_radius
        )
        return {
            "precision": precision,
            "accuracy": accuracy,
            "recall": recall,
            "f1": float(f1_score(torch.tensor(precision), torch.tensor(recall))),
            "inlier_ratio": matched_inlier_ratio(
                src_kp, ref_kp, matches, transform_gt, self.settings.inlier_radius
            ),
        }

    def _thresholds(self, method: str, matches: MatchSet, transform_gt: np.ndarray) -> None:
        """Precision and recall of the mutual matches at each confidence threshold (for the report)."""
        z = torch.from_numpy(matches.log_assignment)[None]
        for threshold in self.settings.thresholds:
            matched, _ = extract_matches(z, float(threshold))
            rows = torch.nonzero(matched[0] >= 0).flatten()
            pairs = torch.stack([rows, matched[0, rows]], dim=1).numpy()
            precision, _, recall = matching_values(
                matches.src_keypoints, matches.ref_keypoints, pairs, transform_gt, self.settings.match_radius
            )
            self.threshold_records.append(ThresholdRecord(method, float(threshold), precision, recall))


def summarise(records: Sequence[PairRecord]) -> dict[str, dict[str, Any]]:
    """Per method, in percent where a rate: Table 1 (matching P/A/R/F1 from pair-averaged P and R),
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
        if not math.isnan(rows[0].precision):
            p, a, r = (
                float(np.mean([getattr(x, key) for x in rows])) for key in ("precision", "accuracy", "recall")
            )
            f1 = float(f1_score(torch.tensor(p), torch.tensor(r)))
            entry["matching"] = {"precision": 100 * p, "accuracy": 100 * a, "recall": 100 * r, "f1": 100 * f1}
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


def ground_truth_after_turn(transform_gt: np.ndarray, src_turn: np.ndarray) -> np.ndarray:
    """The src -> ref ground truth once the source scan is turned: src' = R src, so T' = T inv(R)."""
    return transform_gt @ invert(src_turn)
