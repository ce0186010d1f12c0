"""Keypoint repeatability on hand-made keypoints with a known repeated fraction."""

import math

import numpy as np
import pytest

from dfgat.eval.benchmark import repeatability_values
from dfgat.metrics.keypoints import keypoint_repeatability, range_bin_names, repeatability_by_range


def _turn(degrees: float, translation) -> np.ndarray:
    a = np.radians(degrees)
    t = np.eye(4)
    t[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
    t[:3, 3] = translation
    return t


def test_a_known_share_of_keypoints_repeats_under_the_transform():
    rng = np.random.default_rng(0)
    transform = _turn(30.0, [5.0, -2.0, 0.3])
    src = rng.uniform(-30, 30, size=(100, 3))
    ref = src @ transform[:3, :3].T + transform[:3, 3]
    # 40 of 100 reference keypoints stay within 0.3 m of their source keypoint, 60 move 5 m away along z
    ref[40:] += [0.0, 0.0, 5.0]
    ref[:40] += rng.normal(size=(40, 3)) * 0.1
    assert keypoint_repeatability(src, ref, transform) == pytest.approx(0.4)
    assert keypoint_repeatability(src, ref, transform, mutual=True) == pytest.approx(0.4)
    # a wrong transform (the inverse) repeats nothing; a 5 m radius repeats all
    assert keypoint_repeatability(src, ref, np.linalg.inv(transform)) < 0.05
    assert keypoint_repeatability(src, ref, transform, radius=5.5) == pytest.approx(1.0)


def test_one_way_counts_crowded_neighbours_that_mutual_does_not():
    identity = np.eye(4)
    src = np.array([[0.0, 0, 0], [0.2, 0, 0], [10.0, 0, 0]])
    ref = np.array([[0.1, 0, 0], [50.0, 0, 0]])
    # one way: src 0 and 1 both find ref 0 within 0.5 m (2/3); ref 0 finds src 0 (1/2) -> 7/12
    assert keypoint_repeatability(src, ref, identity) == pytest.approx((2 / 3 + 1 / 2) / 2)
    # mutual: only the pair (src 0, ref 0) -> (1/3 + 1/2) / 2
    assert keypoint_repeatability(src, ref, identity, mutual=True) == pytest.approx((1 / 3 + 1 / 2) / 2)
    assert math.isnan(keypoint_repeatability(src[:0], ref, identity))


def test_repeatability_by_the_keypoints_range_from_their_sensor():
    identity = np.eye(4)
    src = np.array([[5.0, 0, 0], [15.0, 0, 0], [25.0, 0, 0], [26.0, 0, 0]])
    ref = np.array([[5.1, 0, 0], [15.0, 3, 0], [25.0, 0, 0.2], [40.0, 0, 0]])
    near, middle, far = repeatability_by_range(src, ref, identity)
    assert near == 1.0 and middle == 0.0
    assert far == pytest.approx(2 / 4)  # src 25 and ref 25 repeat; src 26 (1.02 m away) and ref 40 do not
    assert range_bin_names() == ["0-10m", "10-20m", "20+m"]
    values = repeatability_values(src, ref, identity)
    assert values["repeatability_0_10m"] == 1.0 and values["repeatability_20m"] == pytest.approx(0.5)
