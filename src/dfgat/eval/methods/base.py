"""What every benchmark method is: a BenchmarkMethod subclass, registered with `register_method`,
whose `run` turns one pair's PairContext into PairRecords.

A new method (a peer's, a user's) is one class in one file:

    @register_method
    class Identity(BenchmarkMethod):
        labels = {"identity": "Identity"}

        def run(self, pair: PairContext) -> list[PairRecord]:
            return [pair.record("identity", RegistrationResult(np.eye(4), 0.0, 0.0, 0))]

Importing its module adds "identity" to METHODS after the methods already registered; the tables
list methods in that order. The registry, not a list kept elsewhere, is what dfgat-eval accepts.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Collection, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from dfgat.data.described_scan import DescribedScan
from dfgat.eval.records import PairRecord, ThresholdRecord, pair_record
from dfgat.pipelines.poses import RegistrationResult, refine_with_icp
from dfgat.pipelines.register import DFGATRegistration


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
    src_frame, ref_frame). pipelines: the loaded learned pipelines by name ('dfgat', 'mdgat').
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
