"""Drive edges made from known poses, for the tests of registration odometry and its pose graph."""

from __future__ import annotations

import numpy as np

from dfgat.geometry.se3 import invert
from dfgat.pipelines.drive_odometry import Edge


def edges_from(poses: np.ndarray, skip: int, icp_fitness: float = 0.9) -> list[Edge]:
    """The trusted edges of a drive posed at `poses` (S, 4, 4): each scan to the `skip` before it."""
    return [
        Edge(i, i - d, invert(poses[i - d]) @ poses[i], icp_fitness, True)
        for i in range(1, len(poses))
        for d in range(1, skip + 1)
        if i - d >= 0
    ]
