"""Grid subsampling and radius neighbours on stacked clouds, without compiled extensions.

Clouds of a batch are stacked: points (sum N_b, 3) with lengths (B,). Neighbour lists are padded
to a fixed width with the "shadow" index sum N_b, which points at an extra zero feature row, so a
KPConv can gather them in one indexing operation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from scipy.spatial import cKDTree


def grid_subsample(points: np.ndarray, voxel_size: float) -> np.ndarray:
    """points: (N, 3) -> (V, 3) float32, the centroid of the points in each occupied voxel, voxels in
    lexicographic order of their (x, y, z) cell."""
    if len(points) == 0:
        return np.zeros((0, 3), dtype=np.float32)
    cells = np.floor(points / voxel_size).astype(np.int64)
    keys = cell_keys(cells)
    if keys is not None:
        _, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
    else:  # a grid too large for one int64 key per cell
        _, inverse, counts = np.unique(cells, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    sums = np.stack(
        [np.bincount(inverse, weights=points[:, axis], minlength=len(counts)) for axis in range(3)], axis=1
    )
    return (sums / counts[:, None]).astype(np.float32)


def cell_keys(cells: np.ndarray) -> np.ndarray | None:
    """Integer cells (N, 3) -> one int64 key per cell (N,), ordered like the (x, y, z) rows, so that
    a 1-D unique stands in for a row unique (it sorts far faster); None when the grid is too large
    for one int64 key per cell."""
    cells = cells - cells.min(axis=0)
    extent = cells.max(axis=0) + 1
    if np.prod(extent.astype(np.float64)) >= 2.0**62:
        return None
    return (cells[:, 0] * extent[1] + cells[:, 1]) * extent[2] + cells[:, 2]


def radius_neighbors(
    queries: np.ndarray,
    supports: np.ndarray,
    query_lengths: np.ndarray,
    support_lengths: np.ndarray,
    radius: float,
    max_neighbors: int,
    trees: list[cKDTree] | None = None,
    workers: int = -1,
) -> np.ndarray:
    """Stacked queries (Q, 3) and supports (S, 3) -> (Q, max_neighbors) int64 indices into the
    stacked supports, nearest first, padded with the shadow index S. Each query only sees the
    supports of its own cloud. `trees`: the supports' per-cloud KD-trees (`cloud_trees`), when the
    caller already has them. `workers`: threads of the tree queries (-1 = every core; 1 where the
    caller already runs one per core, e.g. in a DataLoader worker: same result)."""
    if trees is None:
        trees = cloud_trees(supports, support_lengths)
    neighbors = np.full((len(queries), max_neighbors), len(supports), dtype=np.int64)
    query_start = support_start = 0
    for num_queries, num_supports, tree in zip(query_lengths.tolist(), support_lengths.tolist(), trees):
        if num_queries and num_supports:
            k = min(max_neighbors, num_supports)
            # workers=-1 (default): the queries split over every core (same result, half the time on 2)
            _, index = tree.query(
                queries[query_start : query_start + num_queries],
                k=k,
                distance_upper_bound=radius,
                workers=workers,
            )
            index = index.reshape(num_queries, k)
            valid = index < num_supports
            neighbors[query_start : query_start + num_queries, :k] = np.where(
                valid, index + support_start, len(supports)
            )
        query_start += num_queries
        support_start += num_supports
    return neighbors


def cloud_trees(points: np.ndarray, lengths: np.ndarray) -> list[cKDTree | None]:
    """Stacked clouds (N, 3) with lengths (B,) -> one KD-tree per cloud (None for an empty one)."""
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
    return [
        cKDTree(points[start : start + length]) if length else None
        for start, length in zip(starts.tolist(), lengths.tolist())
    ]


@dataclass
class PyramidLevel:
    """One resolution of the KPConv pyramid, for a batch of stacked clouds.

    points: (N_l, 3); lengths: (B,); neighbors: (N_l, K) into this level; pools: (N_{l+1}, K) into
    this level (None at the coarsest); upsamples: (N_l, 1) into the next coarser level (None at the
    coarsest).
    """

    points: torch.Tensor
    lengths: torch.Tensor
    neighbors: torch.Tensor
    pools: torch.Tensor | None
    upsamples: torch.Tensor | None

    def to(self, device: torch.device) -> PyramidLevel:
        move = lambda t: None if t is None else t.to(device, non_blocking=True)  # noqa: E731
        return PyramidLevel(
            *(move(t) for t in (self.points, self.lengths, self.neighbors, self.pools, self.upsamples))
        )


def build_pyramid(
    points: np.ndarray,
    lengths: np.ndarray,
    first_voxel_size: float,
    num_levels: int,
    radius_factor: float = 2.5,
    max_neighbors: int | list[int] = 32,
    workers: int = -1,
) -> list[PyramidLevel]:
    """Stacked clouds (N, 3) with lengths (B,) -> the KPConv pyramid, level 0 = the input points.

    Level l has voxel size first_voxel_size * 2^l (level 0 is taken as already subsampled);
    neighbours within radius_factor voxels of that level; pooling gathers a coarser point's
    neighbours in the finer level, upsampling takes the nearest coarser point. `workers`: threads of
    the neighbour searches (see `radius_neighbors`).
    """
    if isinstance(max_neighbors, int):
        max_neighbors = [max_neighbors] * num_levels
    level_points, level_lengths = [points.astype(np.float32)], [lengths.astype(np.int64)]
    for level in range(1, num_levels):
        voxel = first_voxel_size * 2**level
        clouds = np.split(level_points[-1], np.cumsum(level_lengths[-1])[:-1])
        coarse = [grid_subsample(cloud, voxel) for cloud in clouds]
        level_points.append(np.concatenate(coarse, axis=0))
        level_lengths.append(np.array([len(c) for c in coarse], dtype=np.int64))

    # every level's per-cloud trees serve three searches: its neighbours, the pooling into it from
    # the next coarser level, and the upsampling to it from the next finer level
    trees = [cloud_trees(pts, lens) for pts, lens in zip(level_points, level_lengths)]
    pyramid = []
    for level in range(num_levels):
        radius = radius_factor * first_voxel_size * 2**level
        pts, lens = level_points[level], level_lengths[level]
        neighbors = radius_neighbors(
            pts, pts, lens, lens, radius, max_neighbors[level], trees[level], workers
        )
        pools = upsamples = None
        if level + 1 < num_levels:
            coarse, coarse_lens = level_points[level + 1], level_lengths[level + 1]
            pools = torch.from_numpy(
                radius_neighbors(
                    coarse, pts, coarse_lens, lens, radius, max_neighbors[level], trees[level], workers
                )
            )
            # a point's own coarse voxel holds a centroid at most a voxel diagonal away, which bounds
            # the nearest-neighbour search exactly (and prunes most of the tree)
            reach = 1.01 * np.sqrt(3.0) * first_voxel_size * 2 ** (level + 1)
            nearest = radius_neighbors(pts, coarse, lens, coarse_lens, reach, 1, trees[level + 1], workers)
            missed = np.flatnonzero(nearest[:, 0] == len(coarse))
            if len(missed):  # float32 rounding far from the origin: search those without the bound
                retry = radius_neighbors(pts, coarse, lens, coarse_lens, np.inf, 1, trees[level + 1], workers)
                nearest[missed] = retry[missed]
            upsamples = torch.from_numpy(nearest)
        pyramid.append(
            PyramidLevel(
                torch.from_numpy(pts), torch.from_numpy(lens), torch.from_numpy(neighbors), pools, upsamples
            )
        )
    return pyramid
