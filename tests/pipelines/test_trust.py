"""The trust rule's voxel count: one 1-D key per cell gives the same count as a row unique of the
cells, on a real-sized scan, a huge extent and an empty scan."""

from __future__ import annotations

import numpy as np

from dfgat.pipelines.poses import RegistrationResult
from dfgat.pipelines.trust import MIN_VOXELS, occupied_voxels, untrusted_reasons


def _row_unique_count(points: np.ndarray, voxel: float) -> int:
    return len(np.unique(np.floor(points / voxel).astype(np.int64), axis=0))


def test_occupied_voxels_counts_the_cells_a_row_unique_counts():
    rng = np.random.default_rng(0)
    scan = np.concatenate([rng.normal(0, 20, (60_000, 3)), rng.uniform(-1, 1, (5_000, 3))])
    for voxel in (0.5, 0.1, 0.01):
        assert occupied_voxels(scan, voxel) == _row_unique_count(scan, voxel)
    far = np.array([[1e17, 0.0, 0.0], [-1e17, 0.0, 0.0], [-1e17, 0.0, 0.1]])  # no single key fits
    assert occupied_voxels(far, 0.5) == _row_unique_count(far, 0.5) == 2
    assert occupied_voxels(np.zeros((0, 3)), 0.5) == 0


def test_a_scan_of_too_few_voxels_is_named_in_the_reasons():
    rng = np.random.default_rng(1)
    sparse = rng.uniform(0, 2, (5_000, 3))  # 2 m cube: 64 cells of 0.5 m
    dense = rng.uniform(-30, 30, (20_000, 3))
    result = RegistrationResult(np.eye(4), 1.0, 0.0, 100, {}, 100, 100)
    reasons = untrusted_reasons(result, sparse, dense, 0.5)
    assert len(reasons) == 1 and "source scan fills 64 voxels" in reasons[0] and str(MIN_VOXELS) in reasons[0]
