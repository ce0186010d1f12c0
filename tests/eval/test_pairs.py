"""The pairs of an evaluation: what their fingerprint, the part of an evaluation journal's key that
says which pairs were evaluated, tells apart."""

from __future__ import annotations

import numpy as np

from dfgat.data.pairs import Pair
from dfgat.eval.pairs import pairs_fingerprint
from dfgat.geometry.se3 import make_transform, rotation_about_axes


def _pairs(seed: int = 0) -> list[Pair]:
    rng = np.random.default_rng(seed)
    return [
        Pair(
            sequence=8,
            src_frame=frame + 10,
            ref_frame=frame,
            distance=10.0,
            transform=make_transform(
                rotation_about_axes(0.0, 0.0, rng.uniform(-0.2, 0.2)), rng.uniform(-10, 10, 3)
            ),
        )
        for frame in range(0, 50, 10)
    ]


def test_evaluations_that_differ_only_in_their_ground_truth_have_other_fingerprints():
    """The same frames with one ground truth re-refined 5 cm away: the records of a journal were
    scored against the old transforms, so a resumed evaluation must not take them."""
    pairs = _pairs()
    same = _pairs()
    assert pairs_fingerprint(pairs) == pairs_fingerprint(same)
    same[2].transform = same[2].transform @ make_transform(np.eye(3), np.array([0.05, 0.0, 0.0]))
    assert pairs_fingerprint(same) != pairs_fingerprint(pairs)
    # and other frames with the same transforms are other pairs too
    moved = _pairs()
    moved[0].src_frame += 1
    assert pairs_fingerprint(moved) != pairs_fingerprint(pairs)


def test_a_ground_truth_that_differs_by_float_noise_keeps_the_fingerprint():
    """Transforms are compared at 1e-9 (a pair list read back, a transform recomputed in another
    order): noise far under that is the same evaluation."""
    pairs = _pairs()
    noisy = _pairs()
    for pair in noisy:
        pair.transform = pair.transform + 1e-14
    assert not np.array_equal(noisy[0].transform, pairs[0].transform)
    assert pairs_fingerprint(noisy) == pairs_fingerprint(pairs)
