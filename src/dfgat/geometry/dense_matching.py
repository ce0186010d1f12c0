"""Dense correspondences from per-point descriptors: a deterministic sample of each scan's points,
then mutual nearest neighbours in descriptor space (the habit of FCGF and D3Feat on KITTI: a few
thousand points per scan, mutual matches, a robust solver over them).

Why a sample and not every point: the mutual check over every voxel of two scans is quadratic in
their size, and the solver's cost grows with the candidates; a few thousand points spread over the
scan keep most of the correct matches. Why deterministic: the same scan must give the same
correspondences on every run and for every thread count (an unseeded random draw does not), so
the samplers here depend on the points alone.

Samplers (`sample_points`):
- 'voxel': one point per cell of a cubic grid with at least N occupied cells (a search on the
  cell size), the first point of each cell in the cloud's order; a grid with
  more than N cells is thinned evenly over grid order (keeping the first N would favour one side).
- 'fps': farthest-point sampling from the first point (exact, O(N V): for a few thousand points).
- 'score': the N points of highest detection score (D3Feat's sampling; ties broken by index).
"""

from __future__ import annotations

import numpy as np

SAMPLERS = ("voxel", "fps", "score")
# the most grids the voxel sampler tries before it settles for the best one it found
_STEPS = 24


def _cells(points: np.ndarray, cell: float) -> np.ndarray:
    """(V, 3) -> the index of the first point of every occupied cell of side `cell`, in grid order
    (x, then y, then z). One integer key per cell: a 1-D unique is far cheaper than a row unique."""
    keys = np.floor((points - points.min(axis=0)) / cell).astype(np.int64)
    extent = keys.max(axis=0) + 1
    flat = (keys[:, 0] * extent[1] + keys[:, 1]) * extent[2] + keys[:, 2]
    _, first = np.unique(flat, return_index=True)
    return first


def voxel_grid_sample(points: np.ndarray, count: int) -> np.ndarray:
    """(V, 3) -> indices (<= count,) sorted: one point per cell of a grid with at least `count` and
    at most about 1.1 `count` occupied cells, evenly thinned to `count`; all points when there are
    no more than that.

    The cell size is searched in a bracket: each guess scales the last by the square root of its
    cell count over `count` (a scan is a surface, so cells fall as the square of their size),
    falling back to the bracket's geometric middle when a guess leaves it."""
    points = np.asarray(points, dtype=np.float64)
    if len(points) <= count:
        return np.arange(len(points), dtype=np.int64)
    low, high = 0.0, float(np.linalg.norm(points.max(axis=0) - points.min(axis=0))) + 1.0
    cell = high / np.sqrt(count)
    chosen = np.arange(len(points), dtype=np.int64)  # what a grid finer than the points gives
    for _ in range(_STEPS):
        first = _cells(points, cell)
        if len(first) >= count:
            low = cell
            if len(first) < len(chosen):
                chosen = first
            if len(first) <= 1.1 * count:
                break
        else:
            high = cell
        guess = cell * np.sqrt(len(first) / count)
        cell = guess if low < guess < high else (np.sqrt(low * high) if low > 0 else high / 2)
    if len(chosen) > count:
        # an even thinning over grid order, so no side of the scan loses more than another
        chosen = chosen[np.linspace(0, len(chosen) - 1, count).round().astype(np.int64)]
    return np.sort(chosen)


def farthest_point_sample(points: np.ndarray, count: int) -> np.ndarray:
    """(V, 3) -> indices (min(count, V),) sorted: farthest-point sampling started at point 0."""
    points = np.asarray(points, dtype=np.float64)
    count = min(count, len(points))
    chosen = np.empty(count, dtype=np.int64)
    if count == 0:
        return chosen
    distance = np.full(len(points), np.inf)
    index = 0
    for k in range(count):
        chosen[k] = index
        step = points - points[index]
        distance = np.minimum(distance, (step * step).sum(axis=1))
        index = int(distance.argmax())
    return np.sort(chosen)


def score_sample(scores: np.ndarray, count: int) -> np.ndarray:
    """(V,) detection scores -> the indices of the `count` highest, sorted (ties: lower index)."""
    order = np.argsort(-np.asarray(scores, dtype=np.float64), kind="stable")
    return np.sort(order[:count]).astype(np.int64)


def sample_points(
    points: np.ndarray, count: int, sampler: str = "voxel", scores: np.ndarray | None = None
) -> np.ndarray:
    """(V, 3) points (and (V,) detection scores for 'score') -> sorted indices of at most `count`
    of them, the same on every run (module docstring)."""
    if count < 1:
        raise ValueError(f"dense sample size {count}: expected a whole number >= 1")
    if sampler == "voxel":
        return voxel_grid_sample(points, count)
    if sampler == "fps":
        return farthest_point_sample(points, count)
    if sampler == "score":
        if scores is None or len(scores) != len(points):
            raise ValueError("sampler 'score' needs one detection score per point")
        return score_sample(scores, count)
    raise ValueError(f"dense sampler {sampler!r}: expected one of {', '.join(SAMPLERS)}")


def mutual_nearest_descriptors(
    src_descriptors: np.ndarray, ref_descriptors: np.ndarray, ratio: float = 1.0, chunk: int = 1024
) -> tuple[np.ndarray, np.ndarray]:
    """src_descriptors (A, D), ref_descriptors (B, D), both L2-normalised -> (pairs (P, 2) of
    (src, ref) row indices that are each other's nearest neighbour in descriptor space, their
    cosine similarity (P,)), in src order.

    `ratio` < 1 also applies Lowe's test on the source side: the nearest neighbour's descriptor
    distance must be below `ratio` times the second nearest's (1: off). The similarities are float64
    dot products over `chunk` source rows at a time (the whole (A, B) matrix of a 5,000-point
    sample would be 200 MB). Float64, because OpenBLAS's float32 product takes another kernel on
    one thread than on two, and its last-bit differences would flip near-ties between runs; its
    float64 product gives the same bits (tests/geometry/test_dense_matching.py checks the pairs and
    similarities for 1 and 2 threads)."""
    src = np.ascontiguousarray(src_descriptors, dtype=np.float64)
    ref_t = np.ascontiguousarray(np.asarray(ref_descriptors, dtype=np.float64).T)  # (D, B)
    count, others = len(src), ref_t.shape[1]
    if count == 0 or others == 0:
        return np.zeros((0, 2), dtype=np.int64), np.zeros(0)
    best_ref = np.empty(count, dtype=np.int64)
    best = np.empty(count, dtype=np.float64)
    second = np.full(count, -np.inf, dtype=np.float64)
    column_best = np.full(others, -np.inf, dtype=np.float64)
    for start in range(0, count, chunk):
        similarity = src[start : start + chunk] @ ref_t  # (chunk, B)
        rows = np.arange(len(similarity))
        best_ref[start : start + chunk] = similarity.argmax(axis=1)
        best[start : start + chunk] = similarity[rows, best_ref[start : start + chunk]]
        # column maxima are a fast reduction, column argmaxes over a row-major matrix are not
        np.maximum(column_best, similarity.max(axis=0), out=column_best)
        if ratio < 1.0 and others > 1:
            second[start : start + chunk] = -np.partition(-similarity, 1, axis=1)[:, 1]
    # mutual: no source row beats this one in its best column; ties fall to the lowest source index
    mutual = best >= column_best[best_ref]
    first_of_column = np.full(others, count, dtype=np.int64)
    rows = np.flatnonzero(mutual)
    np.minimum.at(first_of_column, best_ref[rows], rows)
    mutual[rows] = first_of_column[best_ref[rows]] == rows
    if ratio < 1.0 and others > 1:
        nearest = np.sqrt(np.maximum(2.0 - 2.0 * best, 0.0))
        runner_up = np.sqrt(np.maximum(2.0 - 2.0 * second, 0.0))
        mutual &= nearest < ratio * runner_up
    rows = np.flatnonzero(mutual)
    return np.stack([rows, best_ref[rows]], axis=1).astype(np.int64), best[rows]
