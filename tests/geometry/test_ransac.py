"""dfgat's own RANSAC over correspondences: finds the pose among outliers, and is bit-identical on
repeat and across thread counts (Open3D's parallel RANSAC is not)."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dfgat.geometry.ransac import batched_kabsch, ransac_on_correspondences
from dfgat.geometry.se3 import apply, make_transform, rotation_about_axes
from dfgat.metrics.registration import transform_errors
from helpers.matches import correspondences_with_outliers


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
from dfgat.geometry.ransac import ransac_on_correspondences
src, ref, pairs, _, _ = correspondences_with_outliers(num=300, outlier_share=0.8, noise=0.05)
print(ransac_on_correspondences(src, ref, pairs, seed=0).transformation.tobytes().hex())
"""


def test_ransac_gives_the_same_bits_for_one_and_two_threads():
    outputs = []
    for threads in ("1", "2"):
        env = {
            **os.environ,
            "OMP_NUM_THREADS": threads,
            "OPENBLAS_NUM_THREADS": threads,
            "MKL_NUM_THREADS": threads,
        }
        script = _SCRIPT.format(helpers_root=str(Path(__file__).resolve().parents[1]))
        done = subprocess.run(
            [sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=120
        )
        assert done.returncode == 0, done.stderr
        outputs.append(done.stdout.strip())
    assert outputs[0] == outputs[1] and len(outputs[0]) == 16 * 8 * 2


def test_too_few_or_degenerate_matches_give_the_identity_with_zero_fitness():
    src, ref, pairs, _, _ = correspondences_with_outliers(num=2)
    assert ransac_on_correspondences(src, ref, pairs).fitness == 0.0
    same = np.zeros((10, 3))
    result = ransac_on_correspondences(same, same + 1.0, np.stack([np.arange(10)] * 2, 1))
    assert np.array_equal(result.transformation, np.eye(4)) and result.fitness == 0.0


def test_batched_kabsch_never_returns_a_reflection():
    rng = np.random.default_rng(1)
    src = rng.normal(size=(4, 20, 3))
    ref = src * np.array([1.0, 1.0, -1.0])  # a mirror image: the best rotation, not the reflection
    transforms = batched_kabsch(src, ref)
    assert np.allclose(np.linalg.det(transforms[:, :3, :3]), 1.0)
    truth = make_transform(rotation_about_axes(roll=0.0, pitch=0.0, yaw=0.7), np.array([1.0, 2.0, 3.0]))
    exact = batched_kabsch(src[:1], apply(truth, src[0])[None])[0]
    assert np.allclose(exact, truth, atol=1e-9)
