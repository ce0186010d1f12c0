"""dfgat's own RANSAC over correspondences: finds the pose among outliers, and is bit-identical on
repeat and across thread counts (Open3D's parallel RANSAC is not)."""

from pathlib import Path

import numpy as np
import pytest

from dfgat.geometry.ransac import ransac_on_correspondences
from dfgat.metrics.registration import transform_errors
from helpers.matches import correspondences_with_outliers
from helpers.threads import output_with_threads


def test_ransac_recovers_the_pose_among_70_percent_outliers():
    src, ref, pairs, truth, wrong = correspondences_with_outliers()
    result = ransac_on_correspondences(src, ref, pairs, distance=0.6, max_iteration=50_000, seed=0)
    rte, rre = transform_errors(result.transformation, truth)
    assert rte < 1e-9 and rre < 1e-6  # the refit on the exact inliers
    assert result.fitness == pytest.approx(1.0 - wrong.mean())
    assert result.num_correspondences == len(pairs)


def test_ransac_is_bit_identical_on_repeat():
    src, ref, pairs, truth, _ = correspondences_with_outliers(num=120, outlier_share=0.85, noise=0.05)
    runs = [ransac_on_correspondences(src, ref, pairs, seed=3).transformation for _ in range(3)]
    assert all(np.array_equal(runs[0], run) for run in runs[1:])
    rte, rre = transform_errors(runs[0], truth)
    assert rte < 0.1 and rre < 0.5


_SCRIPT = """
import numpy as np, sys
sys.path.insert(0, {helpers_root!r})
from helpers.matches import correspondences_with_outliers
from helpers.threads import output_with_threads
from dfgat.geometry.ransac import ransac_on_correspondences
src, ref, pairs, _, _ = correspondences_with_outliers(num=300, outlier_share=0.8, noise=0.05)
print(ransac_on_correspondences(src, ref, pairs, seed=0).transformation.tobytes().hex())
"""


def test_ransac_gives_the_same_bits_for_one_and_two_threads():
    script = _SCRIPT.format(helpers_root=str(Path(__file__).resolve().parents[1]))
    outputs = [output_with_threads(script, threads, timeout=120) for threads in (1, 2)]
    assert outputs[0] == outputs[1] and len(outputs[0]) == 16 * 8 * 2
