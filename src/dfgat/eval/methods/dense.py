"""The dense rows: the backbone's dense descriptors, mutual nearest neighbours over a deterministic
sample of each scan's voxels, a robust solver, the dense fine stage (`dfgat.pipelines.register`,
candidates='dense'). The keypoints and the matcher play no part, so a row's time is describing
(voxelise, backbone) plus its own stages.

- dense_ransac: the solver is dfgat's seeded RANSAC.
- dense_robin: the solver is KISS-Matcher's ROBIN pruning + GNC-TLS (needs kiss-matcher).
Both take every other pose setting (sample size, sampler, inlier distance, fine stage) from the
DFGAT pipeline of the run, so the two solvers are measured on the same candidates."""

from __future__ import annotations

from typing import ClassVar

from dfgat.eval.methods.base import BenchmarkMethod, MethodInputs, PairContext, register_method
from dfgat.eval.methods.kiss_matcher import kiss_matcher_missing
from dfgat.eval.records import PairRecord
from dfgat.pipelines.register import DFGATRegistration

# the describing stages a dense row uses (the keypoint stages are the matcher's)
DENSE_DESCRIBE_STAGES = ("voxelise", "backbone")


class DenseMethod(BenchmarkMethod):
    needs_keypoints = True  # the described entries, with their dense points
    needs_dense = True
    requires_pipeline = "dfgat"
    solver: ClassVar[str]

    def __init__(self, wanted):
        super().__init__(wanted)
        self._variants: dict[int, DFGATRegistration] = {}

    def pipeline(self, pair: PairContext) -> DFGATRegistration:
        base = pair.pipelines["dfgat"]
        if id(base) not in self._variants:
            self._variants[id(base)] = base.variant(candidates="dense", solver=self.solver)
        return self._variants[id(base)]

    def run(self, pair: PairContext) -> list[PairRecord]:
        assert pair.src_entry is not None and pair.ref_entry is not None  # needs_keypoints
        result = self.pipeline(pair).pose(None, pair.src_entry, pair.ref_entry)
        describe = {k: v for k, v in pair.describe_timings.items() if k in DENSE_DESCRIBE_STAGES}
        result.timings = {**describe, **result.timings}
        (name,) = self.labels
        return [pair.record(name, result)]


@register_method
class DenseRansac(DenseMethod):
    labels = {"dense_ransac": "Dense descriptors + RANSAC"}
    solver = "ransac"


@register_method
class DenseRobin(DenseMethod):
    labels = {"dense_robin": "Dense descriptors + ROBIN/GNC"}
    solver = "robin_gnc"

    @classmethod
    def cannot_run(cls, inputs: MethodInputs) -> str | None:
        return super().cannot_run(inputs) or kiss_matcher_missing()
