"""The correspondences a pose is solved from: the matcher's most confident assignment rows, and the
dense candidates (mutual nearest neighbours of the backbone's dense descriptors over a deterministic
sample of each scan), alone or as their union (`dfgat.pipelines.register`'s `candidates`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dfgat.data.described_scan import DescribedScan
from dfgat.geometry.dense_matching import SAMPLERS, mutual_nearest_descriptors, sample_points


def confident_rows(probability: np.ndarray, count: int) -> tuple[np.ndarray, np.ndarray]:
    """(M, N) assignment probabilities -> the `count` rows of highest confidence, each with its best
    real column: pairs (Q, 2) of (row, column) and their probabilities (Q,), most confident first."""
    best_col, best_p = probability.argmax(axis=1), probability.max(axis=1)
    top = np.argsort(-best_p, kind="stable")[:count]
    return np.stack([top, best_col[top]], axis=1).astype(np.int64), best_p[top]


@dataclass
class DenseSettings:
    """The dense correspondence stage: `samples` points of each scan by `sampler` ('voxel', 'fps'
    or 'score'; `dfgat.geometry.dense_matching`), mutual nearest neighbours of their descriptors,
    Lowe's `ratio` test on top when below 1."""

    samples: int = 2000
    sampler: str = "voxel"
    ratio: float = 1.0

    def __post_init__(self) -> None:
        if int(self.samples) < 3:
            raise ValueError(f"dense samples={self.samples}: expected a whole number >= 3")
        if self.sampler not in SAMPLERS:
            raise ValueError(f"dense sampler={self.sampler!r}: expected one of {', '.join(SAMPLERS)}")
        if not 0.0 < float(self.ratio) <= 1.0:
            raise ValueError(f"dense ratio={self.ratio}: expected a value in (0, 1] (1: no ratio test)")
        self.samples, self.ratio = int(self.samples), float(self.ratio)


def dense_candidates(
    src: DescribedScan, ref: DescribedScan, settings: DenseSettings
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Two described scans with their dense points, descriptors and scores -> the dense candidates: source
    points (C, 3), reference points (C, 3) row by row and their descriptor similarity (C,), from a
    deterministic sample of each scan (`DenseSettings`); and the two samples' points (S, 3), (T, 3)
    (the solver scores a pose by their overlap)."""
    chosen = []
    for scan in (src, ref):
        if scan.dense_points is None or scan.dense_descriptors is None:
            raise ValueError("dense candidates need scans described with keep_dense=True")
        chosen.append(sample_points(scan.dense_points, settings.samples, settings.sampler, scan.dense_scores))
    pairs, similarity = mutual_nearest_descriptors(
        src.dense_descriptors[chosen[0]], ref.dense_descriptors[chosen[1]], settings.ratio
    )
    src_sample = src.dense_points[chosen[0]].astype(np.float64)
    ref_sample = ref.dense_points[chosen[1]].astype(np.float64)
    return src_sample[pairs[:, 0]], ref_sample[pairs[:, 1]], similarity, src_sample, ref_sample


@dataclass
class Candidates:
    """The correspondences a pose is solved from: src (K, 3), ref (K, 3) row by row, weights (K,)
    >= 0 (assignment probability or descriptor similarity), and `from_matcher`: the first that many
    rows are the matcher's (a union lists the matcher's rows first). src_cloud (S, 3), ref_cloud
    (T, 3): the dense samples the candidates were taken among, for the solver's overlap score (None
    with the matcher's candidates alone: the matched keypoints serve)."""

    src: np.ndarray
    ref: np.ndarray
    weights: np.ndarray
    from_matcher: int
    src_cloud: np.ndarray | None = None
    ref_cloud: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.src)


CANDIDATE_SOURCES = ("matcher", "dense", "union")
