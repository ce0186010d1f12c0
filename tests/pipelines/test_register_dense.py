"""The registration's pose stage with dense candidates: a dense pose on entries with a known
motion, the union's ordering (matcher rows first), and the untrusted-result rule recalibrated for
dense candidates (unrelated real scans refused, a real pair trusted)."""

from pathlib import Path

import numpy as np
import pytest

from dfgat.data.described_scan import DescribedScan
from dfgat.geometry.se3 import apply, make_transform, rotation_about_axes
from dfgat.metrics.registration import transform_errors
from dfgat.pipelines.candidates import DenseSettings, dense_candidates
from dfgat.pipelines.register import DFGATRegistration, MatchSet
from dfgat.pipelines.trust import MIN_DENSE_INLIERS
from dfgat.weights import load_weights

DEV = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "real" / "dev"


def entry(points, descriptors, scores=None):
    count = len(points)
    return DescribedScan(
        xyz=points[:8].astype(np.float32),
        scores=np.ones(8, dtype=np.float32),
        descriptors=descriptors[:8].astype(np.float32),
        fpfh=np.zeros((8, 33), dtype=np.float32),
        patches=np.zeros((8, 4, 3), dtype=np.float32),
        global_feature=np.zeros(4, dtype=np.float32),
        dense_points=points.astype(np.float32),
        dense_descriptors=descriptors.astype(np.float32),
        dense_scores=np.ones(count, dtype=np.float32) if scores is None else scores,
    )


def moved_pair(num=3000, seed=0, descriptor_noise=0.6):
    """A source cloud with random unit descriptors and its image under a known motion, whose
    descriptors are the source's with noise: many, not all, mutual matches are correct."""
    rng = np.random.default_rng(seed)
    truth = make_transform(rotation_about_axes(roll=0.01, pitch=-0.02, yaw=0.8), np.array([4.0, -6.0, 0.3]))
    src = rng.uniform(-30, 30, (num, 3)) * np.array([1.0, 1.0, 0.1])
    descriptors = rng.normal(size=(num, 16))
    descriptors /= np.linalg.norm(descriptors, axis=1, keepdims=True)
    ref_descriptors = descriptors + descriptor_noise * rng.normal(size=descriptors.shape) / 4
    ref_descriptors /= np.linalg.norm(ref_descriptors, axis=1, keepdims=True)
    order = rng.permutation(num)
    ref = apply(truth, src)[order]
    return entry(src, descriptors), entry(ref, ref_descriptors[order]), truth


@pytest.fixture(scope="module")
def weights():
    return load_weights()


def test_a_dense_pose_recovers_a_known_motion_with_either_solver(weights):
    src, ref, truth = moved_pair()
    for solver in ("ransac", "robin_gnc"):
        pipeline = DFGATRegistration(weights, candidates="dense", solver=solver, fine_radius=2.0)
        result = pipeline.pose(None, src, ref)
        rte, rre = transform_errors(result.transformation, truth)
        assert rte < 0.01 and rre < 0.01, (solver, rte, rre)
        assert result.num_candidates > 100 and result.num_inliers >= 0.5 * result.num_candidates
        assert {"dense_match", "pose", "fine"} <= set(result.timings)
    # the same entries, the same correspondences, the same bits
    pipeline = DFGATRegistration(weights, candidates="dense")
    first, second = pipeline.pose(None, src, ref), pipeline.pose(None, src, ref)
    assert np.array_equal(first.transformation, second.transformation)


def test_the_union_lists_the_matchers_rows_first(weights):
    src, ref, _ = moved_pair(num=600)
    rng = np.random.default_rng(1)
    candidates = np.stack([rng.permutation(8)[:5], rng.permutation(8)[:5]], axis=1)
    confidence = np.linspace(0.9, 0.5, 5)
    matches = MatchSet(
        src.xyz, ref.xyz, candidates[:2], confidence[:2], candidates, confidence, np.zeros((9, 9))
    )
    union = DFGATRegistration(weights, candidates="union", pose_matches=0).pose_candidates(matches, src, ref)
    dense_src, dense_ref, similarity, src_sample, _ = dense_candidates(src, ref, DenseSettings())
    assert union.from_matcher == 5 and len(union) == 5 + len(dense_src)
    assert np.array_equal(union.src[:5], src.xyz[candidates[:, 0]].astype(np.float64))
    assert np.array_equal(union.ref[:5], ref.xyz[candidates[:, 1]].astype(np.float64))
    assert np.array_equal(union.weights[:5], confidence)
    assert np.array_equal(union.src[5:], dense_src) and np.array_equal(union.weights[5:], similarity)
    assert np.array_equal(union.src_cloud, src_sample) and len(src_sample) == 600
    only_matcher = DFGATRegistration(weights, candidates="matcher").pose_candidates(matches)
    assert len(only_matcher) == 5 and only_matcher.from_matcher == 5
    with pytest.raises(ValueError, match="candidates='union' needs the matcher's matches"):
        DFGATRegistration(weights, candidates="union").pose_candidates(None, src, ref)


def test_pose_settings_are_checked_by_name(weights):
    for kwargs, message in (
        ({"candidates": "keypoints"}, "candidates='keypoints': expected one of matcher, dense, union"),
        ({"solver": "teaser"}, "solver='teaser': expected one of ransac, robin_gnc"),
        ({"ransac_confidence": 1.0}, "ransac_confidence=1.0"),
        ({"max_patches": 0}, "max_patches=0"),
    ):
        with pytest.raises(ValueError, match=message):
            DFGATRegistration(weights, **kwargs)
    for kwargs, message in (
        ({"samples": 2}, "dense samples=2"),
        ({"sampler": "random"}, "dense sampler='random'"),
        ({"ratio": 1.5}, "dense ratio=1.5"),
    ):
        with pytest.raises(ValueError, match=message):
            DenseSettings(**kwargs)


def read_dev_scan(drive, index):
    from dfgat.data.scan_folders import ScanFolder

    return ScanFolder(DEV / drive).read_scan(index).xyz.astype(np.float64)


@pytest.mark.skipif(not DEV.is_dir(), reason="../shared/data/real/dev is not present")
def test_unrelated_real_scans_are_refused_and_a_real_pair_is_trusted(weights):
    pipeline = DFGATRegistration(weights)
    assert pipeline.candidates == "union" and pipeline.min_inliers == MIN_DENSE_INLIERS
    # scans of different drives (a city street, a road, an indoor hall): no pose relates them
    unrelated = [
        (read_dev_scan("kitti_raw_city_1", 0), read_dev_scan("mulls_kitti16", 8)),
        (read_dev_scan("balm_os0_indoor", 3), read_dev_scan("kitti_raw_city_2", 5)),
        (read_dev_scan("mulls_kitti16", 2), read_dev_scan("kitti_raw_city_2", 12)),
    ]
    for src_scan, ref_scan in unrelated:
        result, _ = pipeline.register(src_scan, ref_scan)
        reasons = pipeline.untrusted_reasons(result, src_scan, ref_scan)
        assert any("inlier correspondences" in r for r in reasons), (result.num_inliers, reasons)
    # two scans of one drive a few metres apart: trusted, and right
    from dfgat.data.scan_folders import ScanFolder

    folder = ScanFolder(DEV / "mulls_kitti16")
    pair = folder.pairs[0]
    src_scan, ref_scan = (
        folder.read_scan(i).xyz.astype(np.float64) for i in (pair.src_frame, pair.ref_frame)
    )
    result, _ = pipeline.register(src_scan, ref_scan)
    assert pipeline.untrusted_reasons(result, src_scan, ref_scan) == []
    rte, rre = transform_errors(result.transformation, pair.transform)
    assert rte < 0.5 and rre < 1.0, (rte, rre)


@pytest.mark.skipif(not DEV.is_dir(), reason="../shared/data/real/dev is not present")
def test_the_dense_rows_of_the_benchmark_register_a_real_pair_with_their_own_solver(weights):
    from dfgat.data.scan_folders import ScanFolder
    from dfgat.eval.benchmark import RegistrationBenchmark

    folder = ScanFolder(DEV / "kitti_raw_city_2")
    pair = folder.pairs[0]
    src_scan, ref_scan = (folder.read_scan(i).xyz for i in (pair.src_frame, pair.ref_frame))
    # the DFGAT pipeline with the matcher's candidates alone: the dense rows still get dense entries
    pipeline = DFGATRegistration(weights, candidates="matcher", fine_radius=0.0)
    benchmark = RegistrationBenchmark(["dense_ransac", "dense_robin"], dfgat=pipeline)
    records = benchmark.evaluate_pair(src_scan, ref_scan, pair.transform, 1, pair.src_frame, pair.ref_frame)
    assert [r.method for r in records] == ["dense_ransac", "dense_robin"]
    for record in records:
        assert record.success, (record.method, record.rte_cm, record.rre_deg)
        # a dense row's time is describing (voxelise, backbone) plus its own stages, no keypoint stage
        assert {"backbone", "dense_match", "pose"} <= set(record.timings)
        assert "gat" not in record.timings and "keypoints" not in record.timings
