"""kiss_matcher: KISS-Matcher (the optional kiss-matcher package: faster-PFH, ROBIN, GNC-TLS) on the
raw scans, at the benchmark's voxel size; `dfgat.geometry.kiss_matcher` wraps the package."""

from __future__ import annotations

import time

from dfgat.eval.methods.base import BenchmarkMethod, PairContext, register_method
from dfgat.eval.records import PairRecord
from dfgat.geometry.kiss_matcher import kiss_matcher_register
from dfgat.pipelines.poses import RegistrationResult


@register_method
class KissMatcher(BenchmarkMethod):
    labels = {"kiss_matcher": "KISS-Matcher"}

    def run(self, pair: PairContext) -> list[PairRecord]:
        start = time.perf_counter()
        transform, inliers = kiss_matcher_register(pair.src_scan, pair.ref_scan, pair.settings.voxel_size)
        timings = {"kiss_matcher": time.perf_counter() - start}
        return [pair.record("kiss_matcher", RegistrationResult(transform, 0.0, 0.0, inliers, timings))]
