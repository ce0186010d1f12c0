"""kiss_matcher: KISS-Matcher (the optional kiss-matcher package: faster-PFH, ROBIN, GNC-TLS) on the
raw scans, at the benchmark's voxel size; `dfgat.geometry.kiss_matcher` wraps the package."""

from __future__ import annotations

import time

from dfgat.eval.methods.base import BenchmarkMethod, MethodInputs, PairContext, register_method
from dfgat.eval.records import PairRecord
from dfgat.geometry.kiss_matcher import kiss_matcher_available, kiss_matcher_register
from dfgat.pipelines.poses import RegistrationResult

NOT_INSTALLED = "needs kiss-matcher, which is not installed (pip install kiss-matcher)"


def kiss_matcher_missing() -> str | None:
    """Why a method built on the optional kiss-matcher package cannot run, None when it can."""
    return None if kiss_matcher_available() else NOT_INSTALLED


@register_method
class KissMatcher(BenchmarkMethod):
    labels = {"kiss_matcher": "KISS-Matcher"}

    @classmethod
    def cannot_run(cls, inputs: MethodInputs) -> str | None:
        return super().cannot_run(inputs) or kiss_matcher_missing()

    def run(self, pair: PairContext) -> list[PairRecord]:
        start = time.perf_counter()
        transform, inliers = kiss_matcher_register(pair.src_scan, pair.ref_scan, pair.settings.voxel_size)
        timings = {"kiss_matcher": time.perf_counter() - start}
        return [pair.record("kiss_matcher", RegistrationResult(transform, 0.0, 0.0, inliers, timings))]
