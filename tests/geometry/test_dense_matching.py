"""The dense correspondence stage's maths: deterministic samples of a scan's points and mutual
nearest neighbours in descriptor space, the same whatever the BLAS's thread count."""

import numpy as np
import pytest

from dfgat.geometry.dense_matching import (
    farthest_point_sample,
    mutual_nearest_descriptors,
    sample_points,
    score_sample,
    voxel_grid_sample,
)
from helpers.threads import output_with_threads


def street(num=20_000, seed=0):
    """A ground plane 80 x 80 m with a dense patch near the origin (as a LiDAR sees the near field)."""
    rng = np.random.default_rng(seed)
    far = np.column_stack([rng.uniform(-40, 40, (num // 2, 2)), np.zeros(num // 2)])
    near = np.column_stack([rng.normal(0, 3, (num // 2, 2)), np.zeros(num // 2)])
    return np.concatenate([far, near])


def test_the_voxel_sample_is_even_sized_and_the_same_on_repeat():
    points = street()
    chosen = voxel_grid_sample(points, 3000)
    assert len(chosen) == 3000 and len(np.unique(chosen)) == 3000
    assert np.array_equal(chosen, np.sort(chosen))
    assert np.array_equal(chosen, voxel_grid_sample(points.copy(), 3000))
    # an even grid: the dense near patch (half the points) gets far less than half the sample
    near = (np.abs(points[chosen, :2]) < 6).all(axis=1).mean()
    assert near < 0.15
    # and the sample reaches every quadrant's far corner
    for sx in (-1, 1):
        for sy in (-1, 1):
            corner = np.array([30.0 * sx, 30.0 * sy, 0.0])
            assert np.linalg.norm(points[chosen] - corner, axis=1).min() < 3.0
    assert np.array_equal(voxel_grid_sample(points[:100], 3000), np.arange(100))


def test_the_voxel_sample_thins_evenly_over_the_whole_grid():
    """1600 posts 10 m apart, a few points each, sampled to 1550: the grid that holds at least 1550
    cells has a cell per post, and the 50 cells too many are dropped across the grid, not the last
    rows of grid order (the far end of the scan in x)."""
    rng = np.random.default_rng(0)
    posts = np.array([(x, y, 0.0) for x in range(0, 400, 10) for y in range(0, 400, 10)], dtype=np.float64)
    points = (posts[:, None, :] + rng.normal(0.0, 0.01, (len(posts), 8, 3))).reshape(-1, 3)
    points = points[rng.permutation(len(points))]
    chosen = voxel_grid_sample(points, 1550)
    assert len(chosen) == 1550
    kept = np.unique(np.round(points[chosen, :2] / 10.0).astype(np.int64), axis=0)
    assert len(kept) == 1550  # one point per post
    per_row = np.bincount(kept[:, 0], minlength=40)  # rows of posts across x
    assert per_row.min() >= 37, per_row


def test_farthest_points_and_scores():
    points = street(4000)
    chosen = farthest_point_sample(points, 200)
    assert len(chosen) == 200 and chosen[0] == 0
    # farthest points cover the extent: every point lies near a chosen one
    gaps = np.linalg.norm(points[:, None, :2] - points[chosen][None, :, :2], axis=2).min(axis=1)
    assert gaps.max() < 10.0
    scores = np.array([0.1, 0.9, 0.5, 0.9, 0.2])
    assert score_sample(scores, 3).tolist() == [1, 2, 3]  # the ties at 0.9 both kept, sorted
    with pytest.raises(ValueError, match="sampler 'score' needs one detection score per point"):
        sample_points(points, 10, "score")
    with pytest.raises(ValueError, match="dense sampler 'random'"):
        sample_points(points, 10, "random")
    with pytest.raises(ValueError, match="dense sample size 0"):
        sample_points(points, 0)


def unit(rows):
    rows = np.asarray(rows, dtype=np.float64)
    return rows / np.linalg.norm(rows, axis=1, keepdims=True)


def test_mutual_nearest_descriptors_on_a_hand_example():
    src = unit([[1, 0, 0], [0, 1, 0], [0.9, 0.1, 0], [0, 0, 1]])
    ref = unit([[1, 0.05, 0], [0, 1, 0.1], [0.0, 0.2, -1]])
    pairs, similarity = mutual_nearest_descriptors(src, ref)
    # src 2's nearest is ref 0, but ref 0's nearest is src 0: only 0-0 and 1-1 are mutual; src 3's
    # nearest (ref 1) prefers src 1
    assert pairs.tolist() == [[0, 0], [1, 1]]
    assert np.allclose(similarity, [src[0] @ ref[0], src[1] @ ref[1]])
    # two identical source rows tie for a column: the first keeps it
    tied, _ = mutual_nearest_descriptors(unit([[1, 0, 0], [1, 0, 0]]), unit([[1, 0, 0], [0, 1, 0]]))
    assert tied.tolist() == [[0, 0]]
    # Lowe's ratio: a source row whose two nearest are alike is dropped
    ambiguous = unit([[1, 1, 0]])
    assert len(mutual_nearest_descriptors(ambiguous, unit([[1, 0.98, 0], [0.98, 1, 0]]), ratio=0.8)[0]) == 0
    assert len(mutual_nearest_descriptors(ambiguous, unit([[1, 0.98, 0], [0.98, 1, 0]]))[0]) == 1
    empty, _ = mutual_nearest_descriptors(np.zeros((0, 3)), ref)
    assert empty.shape == (0, 2)


_SCRIPT = """
import numpy as np
from dfgat.geometry.dense_matching import mutual_nearest_descriptors, sample_points
rng = np.random.default_rng(0)
points = rng.uniform(-40, 40, (12000, 3))
d = rng.normal(size=(12000, 32)); d /= np.linalg.norm(d, axis=1, keepdims=True)
e = d + 0.3 * rng.normal(size=d.shape); e /= np.linalg.norm(e, axis=1, keepdims=True)
a, b = sample_points(points, 5000), sample_points(points[::-1].copy(), 5000)
pairs, similarity = mutual_nearest_descriptors(d[a], e[::-1][b])
print(len(pairs), pairs.tobytes().hex()[:64], similarity.tobytes().hex()[-64:], hash(pairs.tobytes()))
"""


def test_dense_correspondences_are_the_same_for_one_and_two_threads():
    outputs = [output_with_threads(_SCRIPT, threads) for threads in (1, 2)]
    assert outputs[0] == outputs[1]
    assert int(outputs[0].split()[0]) > 500  # a real set of matches, not an empty one
