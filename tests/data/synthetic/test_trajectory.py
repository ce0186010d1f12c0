"""The drives' routes: a random walk, and the two that come back to where they were for loop
closures (out and back, the street seen the other way round; a circuit driven round again)."""

from __future__ import annotations

import numpy as np
import pytest

from dfgat.data.synthetic.scene import build_scene
from dfgat.data.synthetic.trajectory import ROUTES, plan_trajectory


@pytest.fixture(scope="module")
def scene():
    return build_scene(seed=11)


def _drive(scene, route: str, seconds: float = 120.0, seed: int = 4):
    trajectory = plan_trajectory(scene, seconds, 1.73, np.random.default_rng(seed), route_kind=route)
    times = np.arange(0.0, seconds, 0.5)
    return trajectory.poses_at(times)


def _revisits(
    poses: np.ndarray, radius: float = 5.0, min_travel: float = 60.0
) -> list[tuple[int, int, float]]:
    """(i, j, heading change in degrees) for each pose i with an earlier pose j within `radius`
    after at least `min_travel` metres of driving."""
    travelled = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1))])
    found = []
    for i in range(len(poses)):
        earlier = np.flatnonzero(travelled <= travelled[i] - min_travel)
        if len(earlier):
            gaps = np.linalg.norm(poses[earlier, :2, 3] - poses[i, :2, 3], axis=1)
            j = int(earlier[np.argmin(gaps)])
            if gaps.min() <= radius:
                heading = np.degrees(
                    np.arctan2(poses[i, 1, 0], poses[i, 0, 0]) - np.arctan2(poses[j, 1, 0], poses[j, 0, 0])
                )
                found.append((i, j, abs((heading + 180.0) % 360.0 - 180.0)))
    return found


def test_an_out_and_back_drive_comes_back_the_other_way_round(scene):
    poses = _drive(scene, "out_and_back")
    revisits = _revisits(poses)
    assert len(revisits) > 20, "the way back passes the way out"
    assert np.median([turn for *_, turn in revisits]) > 150  # seen from the other direction


def test_a_circuit_is_driven_round_again_the_same_way(scene):
    poses = _drive(scene, "circuit")
    revisits = _revisits(poses)
    assert len(revisits) > 20, "the second lap passes the first"
    assert np.median([turn for *_, turn in revisits]) < 30  # the same direction


def test_routes_are_seeded_and_named(scene):
    for route in ROUTES:
        np.testing.assert_array_equal(_drive(scene, route, seconds=30.0), _drive(scene, route, seconds=30.0))
    with pytest.raises(ValueError, match="route='loop': expected one of random, out_and_back, circuit"):
        _drive(scene, "loop")
