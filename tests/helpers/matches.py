"""Correspondences with a known pose and a known share of outliers, for the RANSAC tests."""

import numpy as np

from dfgat.geometry.se3 import apply, make_transform, rotation_about_axes


def correspondences_with_outliers(num=200, outlier_share=0.7, noise=0.0, seed=0):
    """`num` source points (num, 3) in a 60 m cube, their images under a known pose with Gaussian
    `noise` (m), and a share of them replaced by random points -> (src, ref, pairs (num, 2) index
    pairs i-i, truth (4, 4), wrong (num,) bool: the outliers)."""
    rng = np.random.default_rng(seed)
    truth = make_transform(rotation_about_axes(roll=0.0, pitch=0.05, yaw=2.1), np.array([7.0, -3.0, 0.4]))
    src = rng.uniform(-30, 30, size=(num, 3))
    ref = apply(truth, src) + rng.normal(size=(num, 3)) * noise
    wrong = rng.random(num) < outlier_share
    ref[wrong] = rng.uniform(-30, 30, size=(int(wrong.sum()), 3))
    return src, ref, np.stack([np.arange(num), np.arange(num)], 1), truth, wrong
