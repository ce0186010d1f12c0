"""keypoints_ransac: the backbone's top keypoints with their descriptors, RANSAC over the nearest
descriptor matches of both directions (as D3Feat registers); Table 1 scores its mutual matches. It
shares the pair's described keypoints with the learned matchers, so its time includes describing."""

from __future__ import annotations

import time

from dfgat.eval.methods.base import BenchmarkMethod, PairContext, register_method
from dfgat.eval.records import PairRecord, match_record_values
from dfgat.pipelines.keypoint_registration import match_and_register
from dfgat.pipelines.poses import RegistrationResult


@register_method
class KeypointsRansac(BenchmarkMethod):
    labels = {"keypoints_ransac": "Backbone keypoints + RANSAC"}
    # the keypoints are the benchmark's backbone's, and so is the default RANSAC distance (its grid)
    needs_keypoints = True

    def run(self, pair: PairContext) -> list[PairRecord]:
        cfg, src, ref = pair.settings, pair.src_entry, pair.ref_entry
        assert src is not None and ref is not None and pair.keypoints is not None  # needs_keypoints
        first_voxel_size = pair.keypoints.backbone.first_voxel_size
        start = time.perf_counter()
        keypoints = match_and_register(
            src.xyz,
            src.descriptors,
            ref.xyz,
            ref.descriptors,
            ransac_distance=cfg.keypoint_ransac_distance or 2.0 * first_voxel_size,
            ransac_iterations=cfg.keypoint_ransac_iterations,
            seed=cfg.seed,
        )
        timings = {**pair.describe_timings, "match_and_ransac": time.perf_counter() - start}
        result = RegistrationResult(
            keypoints.transform, keypoints.fitness, keypoints.inlier_rmse, keypoints.num_matches, timings
        )
        matching = match_record_values(
            src.xyz,
            ref.xyz,
            keypoints.mutual,
            pair.transform_gt,
            cfg.match_radius,
            cfg.inlier_radius,
            cfg.gt_rule,
        )
        return [pair.record("keypoints_ransac", result, **matching, **pair.repeatability)]
