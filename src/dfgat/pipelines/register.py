"""DFGAT end to end on two scans: voxelise, backbone, keypoints, matcher (encoder, graph attention,
Sinkhorn), matches, pose by RANSAC on the matches, a dense fine stage, optional ICP; with seconds per
stage.

Which matches make the pose: Table 1's matches are the mutual argmaxes of the assignment, which a
well-trained matcher keeps precise but few (a weak one: a handful per pair). RANSAC needs more
candidates, so the pose uses the `pose_matches` rows of highest confidence, each with its best real
column (the dustbin excluded) and the assignment probability as its weight: a superset of the mutual
matches that RANSAC's consensus filters. `pose_matches=0` uses the mutual matches alone.

The fine stage (`fine_radius` > 0) is coarse-to-fine matching in the manner of GeoTransformer: the
keypoint matches that are inliers of the coarse pose name pairs of patches (every voxelised point
within `fine_radius` of the two keypoints); inside each pair, mutual nearest neighbours of the dense
backbone descriptors give point correspondences; weighted Kabsch refits over those within
`fine_distances` of the current pose, one round per distance. The descriptors choose the
correspondences, the pose only filters them; it is not ICP (no nearest neighbours in space, no
iteration to convergence). Chosen on the synthetic val split (38 pairs): mean RRE 0.73 -> 0.33 deg,
median 0.43 -> 0.15 deg, RTE 12.8 -> 5.9 cm.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import torch
from torch import Tensor

from dfgat.data.keypoint_cache import CacheEntry
from dfgat.data.keypoint_dataset import entry_tensors, pad_clouds
from dfgat.geometry.registration import weighted_kabsch
from dfgat.geometry.se3 import apply
from dfgat.models.assignment import extract_matches
from dfgat.pipelines.extract import ExtractionSettings, entry_from_scan
from dfgat.pipelines.poses import (
    RegistrationResult,
    dense_patch_matches,
    pose_from_matches,
    refine_with_dense_matches,
    refine_with_icp,
)
from dfgat.weights import Weights

# coordinates beyond this (metres) are map coordinates, not a sensor frame: see register()
LARGE_COORDINATE_M = 1.0e4
# a pose resting on fewer inlier matches, or scans with fewer occupied voxels, is not to be trusted:
# random poses of unrelated scans reach a few chance inliers among the 128 candidates, real pairs 30+
MIN_POSE_INLIERS = 10
MIN_VOXELS = 200


def untrusted_reasons(
    result: RegistrationResult,
    matches: MatchSet,
    src_scan: np.ndarray,
    ref_scan: np.ndarray,
    voxel_size: float,
) -> list[str]:
    """Why a registration cannot be trusted (empty when it can): too few occupied voxels at the
    backbone's voxel size, or too few inlier matches behind the pose."""
    reasons = []
    for name, scan in (("source", src_scan), ("target", ref_scan)):
        voxels = len(
            np.unique(np.floor(np.asarray(scan, dtype=np.float64) / voxel_size).astype(np.int64), axis=0)
        )
        if voxels < MIN_VOXELS:
            reasons.append(
                f"the {name} scan fills {voxels} voxels of {voxel_size:g} m, at least {MIN_VOXELS} expected"
            )
    inliers = int(round(result.fitness * len(matches.candidates)))
    if inliers < MIN_POSE_INLIERS:
        reasons.append(f"the pose rests on {inliers} inlier matches, at least {MIN_POSE_INLIERS} expected")
    return reasons


@dataclass
class MatchSet:
    """The matcher's output for one pair. M source and N reference keypoints.

    src_keypoints: (M, 3), ref_keypoints: (N, 3); mutual: (P, 2) index pairs (src, ref) of the mutual
    argmax matches above the threshold (Table 1's matches), mutual_confidence: (P,);
    candidates: (Q, 2) the pairs the pose is estimated from, candidate_confidence: (Q,);
    log_assignment: (M+1, N+1) with the dustbins last.
    """

    src_keypoints: np.ndarray
    ref_keypoints: np.ndarray
    mutual: np.ndarray
    mutual_confidence: np.ndarray
    candidates: np.ndarray
    candidate_confidence: np.ndarray
    log_assignment: np.ndarray
    timings: dict[str, float] = field(default_factory=dict)

    @cached_property
    def probability(self) -> np.ndarray:
        """(M, N) the assignment's probabilities between real keypoints (dustbins dropped)."""
        return np.exp(self.log_assignment[:-1, :-1])


def resolve_device(name: str | torch.device) -> torch.device:
    """'cpu', 'cuda', 'cuda:1', ... -> torch.device; a GPU that is not there is refused by name."""
    try:
        device = torch.device(name)
    except RuntimeError as error:
        raise ValueError(
            f"device={name!r}: not a device name ({error}); expected cpu, cuda or cuda:N"
        ) from error
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(
            f"device={name!r}: this torch build sees no CUDA GPU (torch {torch.__version__}); use cpu"
        )
    if device.type == "cuda" and device.index is not None and device.index >= torch.cuda.device_count():
        raise ValueError(f"device={name!r}: only {torch.cuda.device_count()} CUDA device(s) visible")
    return device


def encoder_needs(encoder: torch.nn.Module) -> set[str]:
    """The optional cache arrays ('fpfh', 'patches') an encoder reads: the others are not computed."""
    needs = set(getattr(encoder, "input_dims", {})) & {"fpfh", "patches"}
    if getattr(encoder, "name", "") == "pointnet":
        needs.add("patches")
    return needs


def confident_rows(probability: np.ndarray, count: int) -> tuple[np.ndarray, np.ndarray]:
    """(M, N) assignment probabilities -> the `count` rows of highest confidence, each with its best
    real column: pairs (Q, 2) of (row, column) and their probabilities (Q,), most confident first."""
    best_col, best_p = probability.argmax(axis=1), probability.max(axis=1)
    top = np.argsort(-best_p, kind="stable")[:count]
    return np.stack([top, best_col[top]], axis=1).astype(np.int64), best_p[top]


def ransac_on_candidates(
    matches: MatchSet, inlier_distance: float, ransac_iterations: int
) -> RegistrationResult:
    """The coarse stage: RANSAC over the matches' candidate pairs (Q, 2), weighted by their
    confidence (Q,) -> the src -> ref pose, with fitness and inlier RMSE over the candidates."""
    pairs = matches.candidates
    return pose_from_matches(
        matches.src_keypoints[pairs[:, 0]],
        matches.ref_keypoints[pairs[:, 1]],
        matches.candidate_confidence,
        inlier_distance=inlier_distance,
        ransac_iterations=ransac_iterations,
    )


def refit_on_best_matches(
    transformation: np.ndarray,
    src_kp: np.ndarray,
    ref_kp: np.ndarray,
    probability: np.ndarray,
    inlier_distance: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The refit: a pose (4, 4), keypoints (M, 3), (N, 3) and the assignment probabilities (M, N)
    -> (the refitted pose (4, 4), its matches (K, 2) as (src, ref) indices).

    Every row's and every column's best real match (M + N pairs, a pair may come twice) that is an
    inlier of the pose (residual under `inlier_distance`); one weighted Kabsch over those, weighted by
    their probabilities. It averages the keypoints' grid noise over up to M + N matches instead of
    RANSAC's inliers alone. Under 3 inliers, or with no weight on them, the pose is returned as it
    is (a rigid fit needs 3 points)."""
    rows, cols = np.arange(len(src_kp)), np.arange(len(ref_kp))
    both = np.concatenate(
        [np.stack([rows, probability.argmax(axis=1)], 1), np.stack([probability.argmax(axis=0), cols], 1)]
    )
    weights = probability[both[:, 0], both[:, 1]]
    residual = np.linalg.norm(apply(transformation, src_kp[both[:, 0]]) - ref_kp[both[:, 1]], axis=1)
    inliers = residual < inlier_distance
    if inliers.sum() >= 3 and weights[inliers].sum() > 0:
        transformation = weighted_kabsch(src_kp[both[inliers, 0]], ref_kp[both[inliers, 1]], weights[inliers])
    return transformation, both[inliers]


def refine_on_dense_patches(
    transformation: np.ndarray,
    src: CacheEntry,
    ref: CacheEntry,
    src_kp: np.ndarray,
    ref_kp: np.ndarray,
    keypoint_matches: np.ndarray,
    fine_radius: float,
    fine_distances: tuple[float, ...],
) -> np.ndarray:
    """The fine stage (module docstring): a pose (4, 4), the two entries with their dense points and
    descriptors, keypoints (M, 3), (N, 3) and the keypoint matches (K, 2) that name the patch pairs
    -> the pose (4, 4) refitted on the dense matches inside those patches, one round per distance."""
    patches = np.unique(keypoint_matches, axis=0)
    dense_pairs, similarity = dense_patch_matches(
        src.dense_points,
        src.dense_descriptors,
        ref.dense_points,
        ref.dense_descriptors,
        src_kp[patches[:, 0]],
        ref_kp[patches[:, 1]],
        fine_radius,
    )
    refined, _ = refine_with_dense_matches(
        transformation, src.dense_points, ref.dense_points, dense_pairs, similarity, fine_distances
    )
    return refined


def _batch(entry: CacheEntry, num_keypoints: int, device: torch.device) -> dict[str, Tensor]:
    count = min(len(entry.xyz), num_keypoints)
    return {k: v.to(device) for k, v in pad_clouds([entry_tensors(entry, num_keypoints)], count).items()}


class DFGATRegistration:
    """A loaded bundle (`dfgat.weights.load_weights`) as a registration method.

    describe(scan) -> CacheEntry; match(src, ref) -> MatchSet; register(src_scan, ref_scan) ->
    (RegistrationResult mapping src into ref, MatchSet). Scans are (N, 3) in their sensor's frame.
    """

    def __init__(
        self,
        weights: Weights,
        device: torch.device | str = "cpu",
        pose_matches: int = 128,
        inlier_distance: float | None = None,
        ransac_iterations: int = 50_000,
        match_threshold: float | None = None,
        fine_radius: float = 2.0,
        fine_distances: tuple[float, ...] = (0.3, 0.3),
    ):
        self.weights = weights
        self.device = resolve_device(device)
        self.backbone = weights.backbone.to(self.device).eval()
        self.matcher = weights.matcher.to(self.device).eval()
        inference = weights.inference
        self.num_keypoints = int(inference["num_keypoints"])
        self.settings = ExtractionSettings(
            num_keypoints=self.num_keypoints,
            keypoint_radius=float(inference["keypoint_radius"]),
            patch_size=int(inference["patch_size"]),
        )
        self.match_threshold = float(
            inference["match_threshold"] if match_threshold is None else match_threshold
        )
        self.pose_matches = int(pose_matches)
        # a match is an inlier of a pose within 2 voxels of the backbone's grid (0.6 m at 0.3 m):
        # keypoints sit on that grid, so their noise scales with it
        self.inlier_distance = float(
            2.0 * self.backbone.first_voxel_size if inlier_distance is None else inlier_distance
        )
        self.ransac_iterations = int(ransac_iterations)
        if isinstance(fine_distances, (int, float)) or not fine_distances:
            raise ValueError(f"fine_distances={fine_distances!r}: expected a non-empty list of distances (m)")
        if not np.isfinite(fine_radius) or fine_radius < 0:
            raise ValueError(f"fine_radius={fine_radius} must be >= 0 (0: no fine stage)")
        if not all(np.isfinite(d) and d > 0 for d in fine_distances):
            raise ValueError(f"fine_distances={list(fine_distances)}: every distance must be positive (m)")
        self.fine_radius = float(fine_radius)
        self.fine_distances = tuple(float(d) for d in fine_distances)
        self.needs = encoder_needs(self.matcher.encoder)

    def describe(self, scan_xyz: np.ndarray, timings: dict[str, float] | None = None) -> CacheEntry:
        """One scan (N, 3) -> its keypoints with what the matcher's encoder reads."""
        return entry_from_scan(
            self.backbone,
            np.asarray(scan_xyz, dtype=np.float32),
            self.settings,
            self.device,
            self.needs,
            timings,
            keep_dense=self.keeps_dense,
        )

    @property
    def keeps_dense(self) -> bool:
        """Whether `pose` wants the entries' dense points and descriptors (the fine stage is on)."""
        return self.fine_radius > 0

    @torch.no_grad()
    def match(self, src: CacheEntry, ref: CacheEntry) -> MatchSet:
        timings: dict[str, float] = {}
        start = time.perf_counter()
        src_batch = _batch(src, self.num_keypoints, self.device)
        ref_batch = _batch(ref, self.num_keypoints, self.device)
        src_desc, ref_desc = self.matcher.embed(src_batch, ref_batch)
        timings["gat"] = time.perf_counter() - start
        start = time.perf_counter()
        _, log_assignment = self.matcher.assign(src_desc, ref_desc, src_batch["mask"], ref_batch["mask"])
        matches, confidence = extract_matches(log_assignment, self.match_threshold)
        timings["sinkhorn"] = time.perf_counter() - start
        z = log_assignment[0].float().cpu().numpy()
        matches, confidence = matches[0].cpu().numpy(), confidence[0].cpu().numpy()
        rows = np.flatnonzero(matches >= 0)
        mutual = np.stack([rows, matches[rows]], axis=1).astype(np.int64)
        found = MatchSet(
            src_batch["xyz"][0].cpu().numpy(),
            ref_batch["xyz"][0].cpu().numpy(),
            mutual,
            confidence[rows],
            mutual,
            confidence[rows],
            z,
            timings,
        )
        if self.pose_matches > 0:
            found.candidates, found.candidate_confidence = confident_rows(
                found.probability, self.pose_matches
            )
        return found

    def pose(
        self, matches: MatchSet, src: CacheEntry | None = None, ref: CacheEntry | None = None
    ) -> RegistrationResult:
        """The src -> ref pose of a pair's matches, in three stages: RANSAC over the candidates
        (`ransac_on_candidates`), one weighted Kabsch over every row's and every column's best real
        match that is an inlier of RANSAC's pose (`refit_on_best_matches`; chosen on the synthetic val
        split: 13.6 -> 10.5 cm, 0.47 -> 0.35 deg), then the fine stage when it is on
        (`refine_on_dense_patches`, module docstring): `src` and `ref` must then be the entries
        `describe` made for this pair (they carry the dense points), else ValueError. The result's
        fitness and inlier RMSE are RANSAC's, over the candidates; its timings: 'pose' (RANSAC and
        the refit) and 'fine'."""
        if self.keeps_dense and any(e is None or e.dense_points is None for e in (src, ref)):
            raise ValueError(
                "the fine stage needs the entries `describe` made for this pair (with their dense "
                "points): pass pose(matches, src, ref), or build the pipeline with fine_radius=0"
            )
        result = ransac_on_candidates(matches, self.inlier_distance, self.ransac_iterations)
        start = time.perf_counter()
        src_kp, ref_kp = matches.src_keypoints.astype(np.float64), matches.ref_keypoints.astype(np.float64)
        # a pair where RANSAC found no inlier keeps its pose, without refit or fine stage
        best_inliers = np.zeros((0, 2), dtype=np.int64)
        if result.fitness > 0:
            result.transformation, best_inliers = refit_on_best_matches(
                result.transformation, src_kp, ref_kp, matches.probability, self.inlier_distance
            )
        registered = len(best_inliers) >= 3
        result.timings["pose"] += time.perf_counter() - start
        if self.keeps_dense and registered:
            assert src is not None and ref is not None  # checked above
            start = time.perf_counter()
            result.transformation = refine_on_dense_patches(
                result.transformation,
                src,
                ref,
                src_kp,
                ref_kp,
                best_inliers,
                self.fine_radius,
                self.fine_distances,
            )
            result.timings["fine"] = time.perf_counter() - start
        result.num_matches = len(matches.mutual)
        return result

    def register(
        self, src_scan: np.ndarray, ref_scan: np.ndarray, refine: bool = False
    ) -> tuple[RegistrationResult, MatchSet]:
        """Two scans (N, 3), (M, 3) -> the src -> ref pose (ICP-refined when `refine`) and the matches;
        result.timings holds seconds per stage, both scans' describing stages summed.

        Scans in map coordinates far from the origin (over LARGE_COORDINATE_M) are moved by one common
        offset in float64 before the networks' float32 maths (1e7 m in float32 is 1 m coarse) and the
        pose is moved back; scans in their sensor frames are used as they are (the keypoint encoder and
        the normals' orientation read sensor-frame coordinates)."""
        src_scan = np.asarray(src_scan, dtype=np.float64)
        ref_scan = np.asarray(ref_scan, dtype=np.float64)
        offset = ref_scan.mean(axis=0) if len(ref_scan) else np.zeros(3)
        if np.abs(offset).max() <= LARGE_COORDINATE_M:
            offset = np.zeros(3)
        result, matches = self._register(src_scan - offset, ref_scan - offset, refine)
        if offset.any():
            shift, unshift = np.eye(4), np.eye(4)
            shift[:3, 3], unshift[:3, 3] = -offset, offset
            result.transformation = unshift @ result.transformation @ shift
        return result, matches

    def _register(
        self, src_scan: np.ndarray, ref_scan: np.ndarray, refine: bool
    ) -> tuple[RegistrationResult, MatchSet]:
        timings: dict[str, float] = {}
        entries = []
        for scan in (src_scan, ref_scan):
            stage: dict[str, float] = {}
            entries.append(self.describe(scan, stage))
            for key, value in stage.items():
                timings[key] = timings.get(key, 0.0) + value
        matches = self.match(*entries)
        result = self.pose(matches, *entries)
        result.timings = {**timings, **matches.timings, **result.timings}
        if refine:
            result = refine_with_icp(result, src_scan, ref_scan, voxel_size=self.backbone.first_voxel_size)
        return result, matches
