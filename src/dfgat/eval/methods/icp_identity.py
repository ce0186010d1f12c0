"""icp_identity: point-to-plane ICP started from the identity. A sanity row: with no initial guess
ICP only converges on pairs that barely moved (it fails at 10 m)."""

from __future__ import annotations

import numpy as np

from dfgat.eval.methods.base import BenchmarkMethod, PairContext, register_method
from dfgat.eval.records import PairRecord
from dfgat.pipelines.poses import RegistrationResult


@register_method
class ICPFromIdentity(BenchmarkMethod):
    labels = {"icp_identity": "ICP from identity"}

    def run(self, pair: PairContext) -> list[PairRecord]:
        start = RegistrationResult(np.eye(4), 0.0, 0.0, 0)
        return [pair.record("icp_identity", pair.refine(start))]
