"""DFGAT end to end on two scans: voxelise, backbone, keypoints, matcher (encoder, graph attention,
Sinkhorn), candidate correspondences, a robust solver, a dense fine stage, optional ICP; with
seconds per stage.

The pose's candidates (`candidates`):
- 'matcher': Table 1's matches are the mutual argmaxes of the assignment, which a well-trained
  matcher keeps precise but few; the pose uses the `pose_matches` rows of highest confidence, each
  with its best real column (the dustbin excluded) and the assignment probability as its weight.
- 'dense': the backbone's dense descriptors, mutual nearest neighbours over a deterministic sample
  of each scan's voxels (`dfgat.geometry.dense_matching`), weighted by their similarity. The
  keypoints repeat too rarely on real scans of other sensors for the matcher alone to carry the
  pose; the dense descriptors keep what the backbone knows.
- 'union' (the default): both, the matcher's rows first.
A solver (`solver`: dfgat's seeded RANSAC, or ROBIN + GNC-TLS; `dfgat.geometry.solvers`) picks the
candidates that agree on one motion; a weighted Kabsch refit on its inliers follows.

The fine stage (`fine_radius` > 0) is coarse-to-fine matching in the manner of GeoTransformer: the
inlier correspondences of the coarse pose name pairs of patches (every voxelised point within
`fine_radius` of the two ends); inside each pair, mutual nearest neighbours of the dense backbone
descriptors give point correspondences; weighted Kabsch refits over those within `fine_distances`
of the current pose, one round per distance. The descriptors choose the correspondences, the pose
only filters them; it is not ICP (no nearest neighbours in space, no iteration to convergence).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Any

import numpy as np
import torch
from torch import Tensor

from dfgat.data.described_scan import DescribedScan, keypoint_tensors, pad_clouds
from dfgat.geometry.solvers import SOLVERS, PoseSolver, build_solver
from dfgat.models.assignment import extract_matches
from dfgat.pipelines.candidates import (
    CANDIDATE_SOURCES,
    Candidates,
    DenseSettings,
    confident_rows,
    dense_candidates,
)
from dfgat.pipelines.describe import DescriptionSettings, describe_scan, encoder_needs, resolve_device
from dfgat.pipelines.poses import (
    RegistrationResult,
    refine_on_dense_patches,
    refine_with_icp,
    refit_on_best_matches,
    solve_and_refit,
)
from dfgat.pipelines.trust import MIN_DENSE_INLIERS, MIN_POSE_INLIERS, untrusted_reasons
from dfgat.weights import Weights

# coordinates beyond this (metres) are map coordinates, not a sensor frame: see register()
LARGE_COORDINATE_M = 1.0e4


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


def _batch(scan: DescribedScan, num_keypoints: int, device: torch.device) -> dict[str, Tensor]:
    count = min(len(scan.xyz), num_keypoints)
    return {k: v.to(device) for k, v in pad_clouds([keypoint_tensors(scan, num_keypoints)], count).items()}


class DFGATRegistration:
    """A loaded bundle (`dfgat.weights.load_weights`) as a registration method.

    describe(scan) -> DescribedScan; match(src, ref) -> MatchSet; pose(matches, src, ref) ->
    RegistrationResult; register(src_scan, ref_scan) -> (RegistrationResult mapping src into ref,
    MatchSet). Scans are (N, 3) in their sensor's frame.

    Where the pose's candidates come from (`candidates`): 'matcher' (the `pose_matches` most
    confident assignment rows), 'dense' (mutual nearest neighbours of the backbone's dense
    descriptors over a deterministic sample of each scan, `dense`), or 'union' (both, the matcher's
    rows first). Which solver picks among them (`solver`): 'ransac' or 'robin_gnc'
    (`dfgat.geometry.solvers`), with `inlier_distance` as a candidate's inlier bound.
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
        candidates: str = "union",
        solver: str = "ransac",
        dense: DenseSettings | None = None,
        ransac_confidence: float = 0.999,
        noise_bound: float | None = None,
        max_patches: int = 256,
    ):
        # what `variant` rebuilds from
        self._options = {k: v for k, v in locals().items() if k not in ("self", "weights", "__class__")}
        self.weights = weights
        self.device = resolve_device(device)
        self.backbone = weights.backbone.to(self.device).eval()
        self.matcher = weights.matcher.to(self.device).eval()
        inference = weights.inference
        self.num_keypoints = int(inference["num_keypoints"])
        self.settings = DescriptionSettings(
            num_keypoints=self.num_keypoints,
            keypoint_radius=float(inference["keypoint_radius"]),
            patch_size=int(inference["patch_size"]),
        )
        self.match_threshold = float(
            inference["match_threshold"] if match_threshold is None else match_threshold
        )
        self.pose_matches = int(pose_matches)
        # a match is an inlier of a pose within 2 voxels of the backbone's grid (1.0 m at 0.5 m):
        # keypoints and dense points sit on that grid, so their noise scales with it
        voxel = self.backbone.first_voxel_size
        self.inlier_distance = float(2.0 * voxel if inlier_distance is None else inlier_distance)
        self.ransac_iterations = int(ransac_iterations)
        if isinstance(fine_distances, (int, float)) or not fine_distances:
            raise ValueError(f"fine_distances={fine_distances!r}: expected a non-empty list of distances (m)")
        if not np.isfinite(fine_radius) or fine_radius < 0:
            raise ValueError(f"fine_radius={fine_radius} must be >= 0 (0: no fine stage)")
        if not all(np.isfinite(d) and d > 0 for d in fine_distances):
            raise ValueError(f"fine_distances={list(fine_distances)}: every distance must be positive (m)")
        self.fine_radius = float(fine_radius)
        self.fine_distances = tuple(float(d) for d in fine_distances)
        if candidates not in CANDIDATE_SOURCES:
            raise ValueError(f"candidates={candidates!r}: expected one of {', '.join(CANDIDATE_SOURCES)}")
        if solver not in SOLVERS:
            raise ValueError(f"solver={solver!r}: expected one of {', '.join(SOLVERS)}")
        if not 0.0 < ransac_confidence < 1.0:
            raise ValueError(f"ransac_confidence={ransac_confidence}: expected a probability in (0, 1)")
        if max_patches < 1:
            raise ValueError(f"max_patches={max_patches}: expected a whole number >= 1")
        self.candidates = candidates
        # a copy: variants built from these options must not share (and change) one settings object
        self.dense = replace(dense) if dense is not None else DenseSettings()
        self.max_patches = int(max_patches)
        self.solver: PoseSolver = build_solver(
            solver,
            self.inlier_distance,
            iterations=self.ransac_iterations,
            confidence=float(ransac_confidence),
            # KISS-Matcher's noise bound is its voxel size; the backbone's grid is ours
            noise_bound=float(voxel if noise_bound is None else noise_bound),
        )
        self.min_inliers = MIN_POSE_INLIERS if candidates == "matcher" else MIN_DENSE_INLIERS
        self.needs = encoder_needs(self.matcher.encoder)

    def describe(
        self,
        scan_xyz: np.ndarray,
        timings: dict[str, float] | None = None,
        needs: set[str] | frozenset[str] | None = None,
        keep_dense: bool | None = None,
    ) -> DescribedScan:
        """One scan (N, 3) -> its keypoints with what the matcher's encoder reads (and its dense
        points, descriptors and scores when the pose stage reads them). `needs` and `keep_dense`
        widen that for other readers of the same entries (the benchmark's other rows); None: this
        pipeline's own."""
        return describe_scan(
            self.backbone,
            np.asarray(scan_xyz, dtype=np.float32),
            self.settings,
            self.device,
            self.needs if needs is None else needs,
            timings,
            keep_dense=self.keeps_dense if keep_dense is None else keep_dense,
        )

    @property
    def keeps_dense(self) -> bool:
        """Whether `pose` wants the described scans' dense points and descriptors (dense candidates or the
        fine stage)."""
        return self.fine_radius > 0 or self.candidates != "matcher"

    def variant(self, **changes: Any) -> DFGATRegistration:
        """The same networks with other pose settings (e.g. candidates='dense', solver='robin_gnc')."""
        return DFGATRegistration(self.weights, **{**self._options, **changes})

    def untrusted_reasons(
        self, result: RegistrationResult, src_scan: np.ndarray, ref_scan: np.ndarray
    ) -> list[str]:
        """Why this pipeline's `result` for these scans cannot be trusted (empty when it can)."""
        return untrusted_reasons(result, src_scan, ref_scan, self.backbone.first_voxel_size, self.min_inliers)

    @torch.no_grad()
    def match(self, src: DescribedScan, ref: DescribedScan) -> MatchSet:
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

    def pose_candidates(
        self, matches: MatchSet | None, src: DescribedScan | None = None, ref: DescribedScan | None = None
    ) -> Candidates:
        """The candidates the pose is solved from (class docstring): the matcher's rows, the dense
        correspondences of the two described scans, or both with the matcher's first."""
        parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        if self.candidates in ("matcher", "union"):
            if matches is None:
                raise ValueError(f"candidates={self.candidates!r} needs the matcher's matches")
            pairs = matches.candidates
            parts.append(
                (
                    matches.src_keypoints[pairs[:, 0]].astype(np.float64),
                    matches.ref_keypoints[pairs[:, 1]].astype(np.float64),
                    np.asarray(matches.candidate_confidence, dtype=np.float64),
                )
            )
        from_matcher = len(parts[0][0]) if parts else 0
        clouds: tuple[np.ndarray | None, np.ndarray | None] = (None, None)
        if self.candidates in ("dense", "union"):
            if src is None or ref is None:
                raise ValueError(f"candidates={self.candidates!r} needs the two described scans")
            *dense, src_cloud, ref_cloud = dense_candidates(src, ref, self.dense)
            parts.append(tuple(dense))
            clouds = (src_cloud, ref_cloud)
        return Candidates(
            np.concatenate([p[0] for p in parts]).reshape(-1, 3),
            np.concatenate([p[1] for p in parts]).reshape(-1, 3),
            np.concatenate([p[2] for p in parts]),
            from_matcher,
            *clouds,
        )

    def pose(
        self, matches: MatchSet | None, src: DescribedScan | None = None, ref: DescribedScan | None = None
    ) -> RegistrationResult:
        """The src -> ref pose of a pair, in four stages:
        1. the candidates (`pose_candidates`; timing 'dense_match' for the dense ones);
        2. the solver over them, then one weighted Kabsch refit on its inliers, kept when it loses
           no inlier (timing 'pose');
        3. with the matcher's candidates (alone or in the union): one weighted Kabsch over every
           row's and every column's best real match that is an inlier (`refit_on_best_matches`: it
           averages the keypoints' grid noise; chosen on the synthetic val split, for the matcher
           alone and again for the union);
        4. the fine stage when it is on (`refine_on_dense_patches`, module docstring; timing
           'fine'): patches around the inlier correspondences (the refit's keypoint matches, then
           at most `max_patches` of the solver's inliers, the most confident first).
        `src` and `ref` must be the described scans `describe` made for this pair when the dense points are
        read (dense candidates, or the fine stage), else ValueError; `matches` may be None with
        candidates='dense' (the matcher then plays no part). The result's fitness, inlier RMSE and
        num_inliers are over the candidates, under the solver's pose."""
        if self.keeps_dense and any(e is None or e.dense_points is None for e in (src, ref)):
            raise ValueError(
                "dense candidates and the fine stage need the described scans `describe` made for this pair "
                "(with their dense points): pass pose(matches, src, ref), or build the pipeline with "
                "candidates='matcher' and fine_radius=0"
            )
        timings: dict[str, float] = {}
        start = time.perf_counter()
        found = self.pose_candidates(matches, src, ref)
        if self.candidates != "matcher":
            timings["dense_match"] = time.perf_counter() - start
        start = time.perf_counter()
        transformation, inliers, rmse = solve_and_refit(
            self.solver, found.src, found.ref, found.weights, found.src_cloud, found.ref_cloud
        )
        fitness = float(inliers.mean()) if len(found) else 0.0
        num_matches = len(matches.mutual) if matches is not None else len(found)
        result = RegistrationResult(transformation, fitness, rmse, num_matches, timings)
        result.num_inliers, result.num_candidates = int(inliers.sum()), len(found)
        # the patch pairs of the fine stage: inlier correspondences, the most confident first
        centres = np.flatnonzero(inliers)
        centres = centres[np.argsort(-found.weights[centres], kind="stable")][: self.max_patches]
        src_centres, ref_centres = found.src[centres], found.ref[centres]
        if self.candidates in ("matcher", "union") and fitness > 0 and matches is not None:
            src_kp = matches.src_keypoints.astype(np.float64)
            ref_kp = matches.ref_keypoints.astype(np.float64)
            result.transformation, best = refit_on_best_matches(
                result.transformation, src_kp, ref_kp, matches.probability, self.inlier_distance
            )
            if self.candidates == "matcher":
                src_centres, ref_centres = src_kp[best[:, 0]], ref_kp[best[:, 1]]
            else:
                src_centres = np.concatenate([src_kp[best[:, 0]], src_centres])
                ref_centres = np.concatenate([ref_kp[best[:, 1]], ref_centres])
        timings["pose"] = time.perf_counter() - start
        # a pair with fewer than 3 inliers keeps its pose, without fine stage
        if self.fine_radius > 0 and len(src_centres) >= 3:
            assert src is not None and ref is not None  # checked above
            start = time.perf_counter()
            result.transformation = refine_on_dense_patches(
                result.transformation,
                src,
                ref,
                src_centres,
                ref_centres,
                self.fine_radius,
                self.fine_distances,
            )
            timings["fine"] = time.perf_counter() - start
        return result

    def register(
        self, src_scan: np.ndarray, ref_scan: np.ndarray, refine: bool = False, deterministic: bool = False
    ) -> tuple[RegistrationResult, MatchSet]:
        """Two scans (N, 3), (M, 3) -> the src -> ref pose (ICP-refined when `refine`; by dfgat's own
        ICP, the same bit for bit on every run and thread count, when `deterministic`) and the
        matches; result.timings holds seconds per stage, both scans' describing stages summed.

        Scans in map coordinates far from the origin (over LARGE_COORDINATE_M) are moved by one common
        offset in float64 before the networks' float32 maths (1e7 m in float32 is 1 m coarse) and the
        pose is moved back; scans in their sensor frames are used as they are (the keypoint encoder and
        the normals' orientation read sensor-frame coordinates)."""
        src_scan = np.asarray(src_scan, dtype=np.float64)
        ref_scan = np.asarray(ref_scan, dtype=np.float64)
        offset = ref_scan.mean(axis=0) if len(ref_scan) else np.zeros(3)
        if np.abs(offset).max() <= LARGE_COORDINATE_M:
            offset = np.zeros(3)
        result, matches = self._register(src_scan - offset, ref_scan - offset, refine, deterministic)
        if offset.any():
            shift, unshift = np.eye(4), np.eye(4)
            shift[:3, 3], unshift[:3, 3] = -offset, offset
            result.transformation = unshift @ result.transformation @ shift
        return result, matches

    def _register(
        self, src_scan: np.ndarray, ref_scan: np.ndarray, refine: bool, deterministic: bool = False
    ) -> tuple[RegistrationResult, MatchSet]:
        timings: dict[str, float] = {}
        scans = []
        for scan in (src_scan, ref_scan):
            stage: dict[str, float] = {}
            scans.append(self.describe(scan, stage))
            for key, value in stage.items():
                timings[key] = timings.get(key, 0.0) + value
        matches = self.match(*scans)
        result = self.pose(matches, *scans)
        result.timings = {**timings, **matches.timings, **result.timings}
        if refine:
            result = refine_with_icp(
                result,
                src_scan,
                ref_scan,
                voxel_size=self.backbone.first_voxel_size,
                deterministic=deterministic,
            )
        return result, matches
