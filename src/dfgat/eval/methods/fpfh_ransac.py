"""fpfh_ransac, fpfh_ransac_icp: Open3D FPFH of the voxelised scans (normals oriented towards the
sensor) and RANSAC on the feature matches, then ICP from RANSAC's pose. Both rows share
the features and the RANSAC pose; the ICP row's time includes them."""

from __future__ import annotations

import time

from dfgat.eval.methods.base import BenchmarkMethod, PairContext, register_method
from dfgat.eval.records import PairRecord
from dfgat.geometry.features import fpfh_features
from dfgat.geometry.registration import ransac_on_features, voxel_downsample
from dfgat.metrics.registration import matched_inlier_ratio
from dfgat.pipelines.keypoint_registration import descriptor_matches
from dfgat.pipelines.poses import RegistrationResult


@register_method
class FPFHRansac(BenchmarkMethod):
    labels = {"fpfh_ransac": "FPFH + RANSAC", "fpfh_ransac_icp": "FPFH + RANSAC + ICP"}

    def run(self, pair: PairContext) -> list[PairRecord]:
        cfg = pair.settings
        start = time.perf_counter()
        downs = [voxel_downsample(scan, cfg.voxel_size) for scan in (pair.src_scan, pair.ref_scan)]
        features = [fpfh_features(down, cfg.voxel_size) for down in downs]
        describe_s = time.perf_counter() - start
        start = time.perf_counter()
        ransac = ransac_on_features(*downs, *features, cfg.voxel_size, cfg.fpfh_iterations, seed=cfg.seed)
        result = RegistrationResult(
            ransac.transformation,
            ransac.fitness,
            ransac.inlier_rmse,
            ransac.num_correspondences,
            {"fpfh": describe_s, "ransac": time.perf_counter() - start},
        )
        # Table 2's inlier ratio: the mutual FPFH matches RANSAC chooses from (not timed)
        mutual, _ = descriptor_matches(*features)
        ratio = matched_inlier_ratio(*downs, mutual, pair.transform_gt, cfg.inlier_radius)
        records = []
        if "fpfh_ransac" in self.wanted:
            records.append(pair.record("fpfh_ransac", result, inlier_ratio=ratio))
        if "fpfh_ransac_icp" in self.wanted:
            records.append(pair.record("fpfh_ransac_icp", pair.refine(result), inlier_ratio=ratio))
        return records
