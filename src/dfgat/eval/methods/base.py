"""What every benchmark method is: a BenchmarkMethod subclass, registered with `register_method`,
whose `run` turns one pair's PairContext into PairRecords.

A new method (a peer's, a user's) is one class in one file:

    @register_method
    class Identity(BenchmarkMethod):
        labels = {"identity": "Identity"}

        def run(self, pair: PairContext) -> list[PairRecord]:
            return [pair.record("identity", RegistrationResult(np.eye(4), 0.0, 0.0, 0))]

Importing its module adds "identity" to METHODS after the methods already registered; the tables
list methods in that order. The registry, not a list kept elsewhere, is what dfgat-eval accepts, and
each class's `cannot_run` (a pipeline it needs, an optional package) decides whether it runs: the
runner (`dfgat.eval.runner`) knows no method by name.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Collection, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar, Protocol

import numpy as np

from dfgat.data.described_scan import DescribedScan
from dfgat.eval.records import PairRecord, ThresholdRecord, pair_record
from dfgat.models.backbone import KPConvBackbone
from dfgat.pipelines.poses import RegistrationResult, refine_with_icp
from dfgat.pipelines.register import DFGATRegistration

# what a missing learned pipeline takes, by name (BenchmarkMethod.requires_pipeline)
PIPELINE_SOURCES = {
    "dfgat": "DFGAT weights",
    "mdgat": "a matcher trained with model/encoder=mdgat (mdgat_ckpt=<a dfgat-train checkpoint>)",
}


class KeypointSource(Protocol):
    """What describes a pair's scans for the keypoint methods: a DFGATRegistration, or a backbone
    alone (`dfgat.eval.benchmark.BackboneKeypoints`, training's real-pairs validation)."""

    backbone: KPConvBackbone

    def describe(
        self,
        scan_xyz: np.ndarray,
        timings: dict[str, float] | None = None,
        needs: set[str] | frozenset[str] | None = None,
        keep_dense: bool | None = None,
    ) -> DescribedScan: ...


@dataclass(frozen=True)
class MethodInputs:
    """What a benchmark offers its methods: the learned pipelines it has ('dfgat', 'mdgat') and
    whether it describes scans into backbone keypoints."""

    pipelines: frozenset[str] = frozenset()
    keypoints: bool = False


@dataclass
class BenchmarkSettings:
    voxel_size: float = 0.3
    fpfh_iterations: int = 100_000
    keypoint_ransac_distance: float | None = None  # None: 2 voxels of the backbone's grid (0.6 m at 0.3 m)
    keypoint_ransac_iterations: int = 50_000
    icp_distance: float = 0.6
    icp_iterations: int = 50
    match_radius: float = 0.5  # ground truth of the matching metrics (MDGAT); conf/ground_truth
    gt_rule: str = "mutual"  # mutual | mdgat (dfgat.models.assignment)
    min_positive_share: float = 0.0  # Table 1 leaves out pairs with a smaller matchable share
    inlier_radius: float = 1.0  # inlier ratio (GeoTransformer on KITTI)
    thresholds: Sequence[float] = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5)
    seed: int = 0


@dataclass
class PairContext:
    """One pair as every method sees it, with the work they share done once.

    src_scan (N, 3), ref_scan (M, 3); transform_gt (4, 4) maps src into ref; ids: (sequence,
    src_frame, ref_frame). pipelines: the loaded learned pipelines by name ('dfgat', 'mdgat');
    keypoints: what describes the scans (None without a backbone).
    When a method that needs keypoints runs: src_entry, ref_entry are the two scans described once by
    the backbone (keypoints with what the matchers' encoders read), describe_timings the seconds of
    those stages, both scans summed, and repeatability the PairRecord's repeatability fields of those
    keypoints; otherwise None, {} and {}. Methods add their confidence-threshold rows to
    threshold_records."""

    src_scan: np.ndarray
    ref_scan: np.ndarray
    transform_gt: np.ndarray
    ids: tuple[int, int, int]
    settings: BenchmarkSettings
    pipelines: Mapping[str, DFGATRegistration]
    keypoints: KeypointSource | None = None
    src_entry: DescribedScan | None = None
    ref_entry: DescribedScan | None = None
    describe_timings: dict[str, float] = field(default_factory=dict)
    repeatability: dict[str, float] = field(default_factory=dict)
    threshold_records: list[ThresholdRecord] = field(default_factory=list)

    def record(self, method: str, result: RegistrationResult, **values: Any) -> PairRecord:
        """`result` (its pose maps src into ref) scored against this pair's ground truth."""
        return pair_record(method, self.ids, result, self.transform_gt, **values)

    def refine(self, result: RegistrationResult) -> RegistrationResult:
        """Point-to-plane ICP of the two scans from `result`'s pose, with the benchmark's settings."""
        cfg = self.settings
        return refine_with_icp(
            result, self.src_scan, self.ref_scan, cfg.voxel_size, cfg.icp_distance, cfg.icp_iterations
        )


class BenchmarkMethod(ABC):
    """One method, or a family that shares its work (a pose and its ICP-refined variant).

    labels: the rows it can produce, name -> table label, in table order. needs_keypoints: whether
    `run` reads the backbone's keypoint entries of the PairContext; needs_dense: whether it reads
    their dense points, descriptors and scores too. requires_pipeline: the learned
    pipeline ('dfgat' or 'mdgat') it cannot run without, None if it needs none. A benchmark builds
    one instance per family with `wanted`, the rows it asked for."""

    labels: ClassVar[dict[str, str]]
    needs_keypoints: ClassVar[bool] = False
    needs_dense: ClassVar[bool] = False
    requires_pipeline: ClassVar[str | None] = None

    def __init__(self, wanted: Collection[str]):
        self.wanted = tuple(name for name in self.labels if name in wanted)

    @classmethod
    def cannot_run(cls, inputs: MethodInputs) -> str | None:
        """Why this method cannot run with `inputs` (a pipeline it needs, the backbone's keypoints),
        or None when it can. A method with an optional package extends it with that check."""
        if cls.requires_pipeline is not None and cls.requires_pipeline not in inputs.pipelines:
            name = cls.requires_pipeline
            return f"needs {PIPELINE_SOURCES.get(name, f'a {name!r} pipeline, which no benchmark builds')}"
        if cls.needs_keypoints and not inputs.keypoints:
            return "needs the backbone's keypoints (DFGAT weights)"
        return None

    @abstractmethod
    def run(self, pair: PairContext) -> list[PairRecord]:
        """One record per wanted row, in the order of `labels`."""


# name -> the class that produces that row, in registration order (the tables' order)
METHOD_CLASSES: dict[str, type[BenchmarkMethod]] = {}


def register_method(cls: type[BenchmarkMethod]) -> type[BenchmarkMethod]:
    """Class decorator: adds `cls`'s rows to the registry after those already there. A name that is
    taken already is refused (two methods would write the same rows)."""
    taken = [name for name in cls.labels if name in METHOD_CLASSES]
    if taken:
        raise ValueError(f"{cls.__name__}: methods {taken} are registered already")
    for name in cls.labels:
        METHOD_CLASSES[name] = cls
    return cls


class MethodLabels(Mapping[str, str]):
    """Every registered method name -> its table label, in registration order: a live view of
    METHOD_CLASSES, so a method registered later is listed too."""

    def __getitem__(self, name: str) -> str:
        return METHOD_CLASSES[name].labels[name]

    def __iter__(self) -> Iterator[str]:
        return iter(METHOD_CLASSES)

    def __len__(self) -> int:
        return len(METHOD_CLASSES)

    def __repr__(self) -> str:
        return repr(dict(self))


METHODS: Mapping[str, str] = MethodLabels()


def needs_weights(methods: Collection[str]) -> bool:
    """Whether any of the registered `methods` runs on the backbone's keypoints or a learned pipeline
    (so on weights that must be loaded)."""
    return any(
        METHOD_CLASSES[name].needs_keypoints or METHOD_CLASSES[name].requires_pipeline is not None
        for name in methods
    )
