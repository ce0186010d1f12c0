"""Pose solvers over a set of candidate correspondences: which of them agree on one rigid motion.

Two strategies behind one interface (`PoseSolver.solve`), so that every candidate set (a matcher's
rows, dense descriptor matches, their union) can be solved by either and the two compared on the
same candidates:
- `RansacSolver`: dfgat's seeded RANSAC (`dfgat.geometry.ransac`): hypotheses from 3 candidates,
  scored by the overlap of the two clouds, early stop by confidence; deterministic.
- `RobinGncSolver`: KISS-Matcher's back end (`prune_and_solve`): ROBIN's max-clique pruning of the
  candidates that are not pairwise length-consistent, then GNC-TLS for the pose. What decides
  success at a low inlier share is the number of correct candidates, and a max clique finds them
  among 95-99 % outliers where RANSAC needs many hypotheses.

`build_solver(name, **settings)` makes one from a config's name.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from dfgat.geometry.kiss_matcher import kiss_prune_and_solve
from dfgat.geometry.ransac import ransac_on_correspondences
from dfgat.geometry.se3 import apply

SOLVERS = ("ransac", "robin_gnc")


@dataclass
class SolverResult:
    """transformation (4, 4) src -> ref; inliers (K,) bool: the candidates within `distance` of
    the pose (the solver's own inlier distance)."""

    transformation: np.ndarray
    inliers: np.ndarray

    @property
    def num_inliers(self) -> int:
        return int(self.inliers.sum())


class PoseSolver(ABC):
    """src (K, 3) and ref (K, 3) matched row by row -> SolverResult. `src_cloud` (V, 3) and
    `ref_cloud` (W, 3), when given, are the clouds the candidates come from (RANSAC scores its
    hypotheses by their overlap)."""

    distance: float

    @abstractmethod
    def solve(
        self,
        src: np.ndarray,
        ref: np.ndarray,
        src_cloud: np.ndarray | None = None,
        ref_cloud: np.ndarray | None = None,
    ) -> SolverResult: ...

    def _result(self, transformation: np.ndarray, src: np.ndarray, ref: np.ndarray) -> SolverResult:
        residual = np.linalg.norm(apply(transformation, src) - ref, axis=1) if len(src) else np.zeros(0)
        return SolverResult(transformation, residual < self.distance)


@dataclass
class RansacSolver(PoseSolver):
    """dfgat's seeded RANSAC: `iterations` hypotheses at most, stopped early once more draws are
    pointless at `confidence`; a candidate is an inlier within `distance` (m)."""

    distance: float = 1.0
    iterations: int = 50_000
    confidence: float = 0.999
    seed: int = 0

    def solve(self, src, ref, src_cloud=None, ref_cloud=None) -> SolverResult:
        src = np.asarray(src, dtype=np.float64).reshape(-1, 3)
        ref = np.asarray(ref, dtype=np.float64).reshape(-1, 3)
        count = len(src)
        if src_cloud is None or ref_cloud is None:
            # overlap of the matched points themselves
            points_src, points_ref = src, ref
            pairs = np.stack([np.arange(count), np.arange(count)], axis=1)
        else:
            # the candidates become indices into the stacked clouds: [cloud; candidates]
            points_src = np.concatenate([np.asarray(src_cloud, dtype=np.float64).reshape(-1, 3), src])
            points_ref = np.concatenate([np.asarray(ref_cloud, dtype=np.float64).reshape(-1, 3), ref])
            pairs = np.stack([len(src_cloud) + np.arange(count), len(ref_cloud) + np.arange(count)], axis=1)
        found = ransac_on_correspondences(
            points_src,
            points_ref,
            pairs,
            distance=self.distance,
            max_iteration=self.iterations,
            confidence=self.confidence,
            seed=self.seed,
        )
        return self._result(found.transformation, src, ref)


@dataclass
class RobinGncSolver(PoseSolver):
    """KISS-Matcher's ROBIN pruning + GNC-TLS (the kiss-matcher package). `noise_bound` (m) is the
    pruning's and the solver's bound on a correct candidate's residual (KISS-Matcher derives both
    from its voxel size); a candidate is an inlier of the result within `distance` (m)."""

    distance: float = 1.0
    noise_bound: float = 0.5

    def solve(self, src, ref, src_cloud=None, ref_cloud=None) -> SolverResult:
        src = np.asarray(src, dtype=np.float64).reshape(-1, 3)
        ref = np.asarray(ref, dtype=np.float64).reshape(-1, 3)
        if len(src) < 3:
            return self._result(np.eye(4), src, ref)
        transformation, _ = kiss_prune_and_solve(src, ref, self.noise_bound)
        return self._result(transformation, src, ref)


def build_solver(name: str, distance: float, **settings: float | int) -> PoseSolver:
    """'ransac' (iterations, confidence, seed) or 'robin_gnc' (noise_bound) -> the solver; settings
    that the chosen solver does not take are ignored, so one config can hold both."""
    if name == "ransac":
        keys = ("iterations", "confidence", "seed")
        return RansacSolver(distance=float(distance), **{k: settings[k] for k in keys if k in settings})
    if name == "robin_gnc":
        keys = ("noise_bound",)
        return RobinGncSolver(distance=float(distance), **{k: settings[k] for k in keys if k in settings})
    raise ValueError(f"solver {name!r}: expected one of {', '.join(SOLVERS)}")
