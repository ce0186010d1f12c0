"""KISS-Matcher (the `kiss-matcher` package: faster-PFH features, ROBIN graph pruning, a GNC-TLS
solver) as a baseline: what a user would pick instead of a learned method. An optional dependency:
`pip install kiss-matcher` (make install adds it)."""

from __future__ import annotations

import numpy as np


class KissMatcherMissing(ImportError):
    """The optional kiss-matcher package is not installed."""


def kiss_matcher_available() -> bool:
    try:
        import kiss_matcher  # noqa: F401
    except ImportError:
        return False
    return True


def _import_kiss_matcher():
    try:
        import kiss_matcher
    except ImportError as error:
        raise KissMatcherMissing(
            "the KISS-Matcher baseline needs the kiss-matcher package: pip install kiss-matcher"
        ) from error
    return kiss_matcher


def _uncentre(rotation: np.ndarray, translation: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """A pose found on clouds moved by -centre -> (4, 4) the same pose in the clouds' own frame."""
    centred = np.eye(4)
    centred[:3, :3] = np.asarray(rotation, dtype=np.float64)
    centred[:3, 3] = np.asarray(translation, dtype=np.float64)
    shift, unshift = np.eye(4), np.eye(4)
    shift[:3, 3], unshift[:3, 3] = -centre, centre
    return unshift @ centred @ shift


def kiss_prune_and_solve(src: np.ndarray, ref: np.ndarray, noise_bound: float) -> tuple[np.ndarray, int]:
    """KISS-Matcher's back end alone on given correspondences: src (K, 3), ref (K, 3) matched row
    by row -> ((4, 4) src -> ref, the number of candidates ROBIN kept). ROBIN prunes candidates
    that are not pairwise length-consistent within the noise bound, GNC-TLS solves the rest;
    KISS-Matcher sets both bounds from its voxel size (`noise_bound` here). An invalid solution
    comes back as the identity with 0 kept."""
    kiss_matcher = _import_kiss_matcher()
    centre = np.asarray(ref, dtype=np.float64).mean(axis=0)
    # its C++ core takes a list of (3, 1) float32 columns, centred in float64 first
    src_list = [np.ascontiguousarray(row.reshape(3, 1), dtype=np.float32) for row in np.asarray(src) - centre]
    ref_list = [np.ascontiguousarray(row.reshape(3, 1), dtype=np.float32) for row in np.asarray(ref) - centre]
    matcher = kiss_matcher.KISSMatcher(kiss_matcher.KISSMatcherConfig(float(noise_bound)))
    solution = matcher.prune_and_solve(src_list, ref_list)
    if not solution.valid:
        return np.eye(4), 0
    return _uncentre(solution.rotation, solution.translation, centre), int(matcher.get_num_final_inliers())


def kiss_matcher_register(src: np.ndarray, ref: np.ndarray, voxel_size: float) -> tuple[np.ndarray, int]:
    """src (N, 3), ref (M, 3) -> ((4, 4) src -> ref, number of final inlier correspondences).

    A solution the solver marks invalid comes back as the identity with 0 inliers (a failure the
    benchmark counts, not an error)."""
    kiss_matcher = _import_kiss_matcher()
    # its C++ core takes float32 rows; centre both clouds on the reference's mean in float64 first,
    # so large map coordinates keep their precision
    centre = np.asarray(ref, dtype=np.float64).mean(axis=0)
    src32 = np.ascontiguousarray(np.asarray(src, dtype=np.float64) - centre, dtype=np.float32)
    ref32 = np.ascontiguousarray(np.asarray(ref, dtype=np.float64) - centre, dtype=np.float32)
    matcher = kiss_matcher.KISSMatcher(kiss_matcher.KISSMatcherConfig(float(voxel_size)))
    solution = matcher.estimate(src32, ref32)
    if not solution.valid:
        return np.eye(4), 0
    return _uncentre(solution.rotation, solution.translation, centre), int(matcher.get_num_final_inliers())
