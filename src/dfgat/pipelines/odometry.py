"""Every way dfgat poses a drive that comes without a poses file: KISS-ICP odometry, the check that
finds KISS-ICP's motion implausible, the `auto` policy that then falls back, and registration
odometry (DFGAT's global registration of each scan to the ones before it, dfgat.pipelines.drive_odometry,
loaded only when used). `DrivePoser` bundles one such choice for an import
(dfgat.data.scan_import.import_scan_folder takes it: data/ reads and writes files, this module poses).

    poses (S, 4, 4): scan i into the frame of scan 0
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from dfgat.data.io import ScanImportError
from dfgat.files.settings import checked_dataclass
from dfgat.geometry.se3 import invert, pose_difference

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class KissIcpSettings:
    """KISS-ICP's settings that matter here (its defaults otherwise; voxel = max_range / 100 as its
    pipeline does). No deskewing: a folder of scans carries no per-point times."""

    max_range: float = 100.0
    min_range: float = 0.5
    voxel_size: float | None = None


def kiss_icp_odometry(
    scans: Sequence[np.ndarray], settings: KissIcpSettings = KissIcpSettings()
) -> np.ndarray:
    """LiDAR odometry over consecutive scans (S of (N_s, 3)) -> (S, 4, 4) poses of each scan in the
    frame of the first, with KISS-ICP (optional dependency: pip install kiss-icp)."""
    try:
        from kiss_icp.config import KISSConfig
        from kiss_icp.kiss_icp import KissICP
    except ImportError as error:
        raise ScanImportError(
            "odometry needs KISS-ICP: pip install kiss-icp (or give the drive's poses: data.poses=FILE)"
        ) from error
    config = KISSConfig()
    config.data.max_range = float(settings.max_range)
    config.data.min_range = float(settings.min_range)
    config.data.deskew = False
    config.mapping.voxel_size = float(settings.voxel_size or settings.max_range / 100.0)
    odometry = KissICP(config=config)
    poses = []
    for scan in scans:
        odometry.register_frame(np.asarray(scan, dtype=np.float64), np.zeros(0))
        poses.append(np.array(odometry.last_pose, dtype=np.float64))
    return np.stack(poses)


# how a drive without a poses file is posed (conf/odometry): auto checks KISS-ICP and falls back
ODOMETRY_METHODS = ("auto", "kiss_icp", "registration")


@dataclass(frozen=True)
class OdometryCheck:
    """When KISS-ICP's motion is implausible (odometry=auto). A step between consecutive scans fails
    when point-to-plane ICP from it (`max_correspondence_distance`, clouds voxelised at `voxel_size`)
    keeps under `min_fitness` of the scan or moves it further than `max_correction_m` / `_deg`, or,
    for `registration_samples` steps spread over the drive, when registration (which needs no motion
    prior) puts the scan further than that from where KISS-ICP does: ICP shares odometry's blind
    spot (along a featureless road or corridor it stays where it starts, with a good fit), an
    independent registration does not. More than `max_failed_share` of the checked steps failing
    is implausible."""

    max_correspondence_distance: float = 0.3
    voxel_size: float = 0.1
    min_fitness: float = 0.3
    max_correction_m: float = 0.5
    max_correction_deg: float = 2.0
    max_failed_share: float = 0.1
    registration_samples: int = 8


def failed_steps(
    clouds: Sequence[np.ndarray],
    poses: np.ndarray,
    check: OdometryCheck,
    register_steps: Callable[[Sequence[np.ndarray], list[int]], dict[int, np.ndarray | None]] | None = None,
) -> list[int]:
    """The steps i (scan i-1 -> scan i, i >= 1) of `poses` (S, 4, 4) that the check does not confirm
    (OdometryCheck). `register_steps(clouds, steps)` -> {i: T of
    scan i into scan i-1, None when it cannot be trusted} is the independent registration of the
    sampled steps; without it only ICP checks."""
    from dfgat.geometry.registration import icp

    def too_far(step: np.ndarray, found: np.ndarray) -> bool:
        metres, degrees = pose_difference(step, found)
        return metres > check.max_correction_m or degrees > check.max_correction_deg

    failed = set()
    for index in range(1, len(clouds)):
        step = invert(poses[index - 1]) @ poses[index]
        refined = icp(
            clouds[index],
            clouds[index - 1],
            init=step,
            max_correspondence_distance=check.max_correspondence_distance,
            max_iteration=50,
            voxel_size=check.voxel_size,
            method="point_to_plane",
        )
        if refined.fitness < check.min_fitness or too_far(step, refined.transformation):
            failed.add(index)
    if register_steps is not None and check.registration_samples > 0 and len(clouds) > 1:
        count = min(check.registration_samples, len(clouds) - 1)
        sampled = [int(i) for i in np.unique(np.linspace(1, len(clouds) - 1, count).round().astype(int))]
        for index, registered in register_steps(clouds, sampled).items():
            step = invert(poses[index - 1]) @ poses[index]
            if registered is not None and too_far(step, registered):
                failed.add(index)
    return sorted(failed)


class RegistrationOdometry(Protocol):
    """Registration odometry, given by the caller (it needs the trained networks, which data/ does
    not load): `clouds` -> (poses (S, 4, 4) in the first scan's frame, a summary); `steps(clouds,
    indices)` -> {i: T of scan i into scan i-1, None when it cannot be trusted}."""

    def __call__(self, clouds: Sequence[np.ndarray]) -> tuple[np.ndarray, dict[str, Any]]: ...

    def steps(self, clouds: Sequence[np.ndarray], indices: list[int]) -> dict[int, np.ndarray | None]: ...


def drive_poses(
    clouds: Sequence[np.ndarray],
    method: str,
    odometry: KissIcpSettings,
    check: OdometryCheck,
    register_drive: RegistrationOdometry | None,
) -> tuple[np.ndarray, str, dict[str, Any]]:
    """The poses of a drive without a poses file, by `method` (ODOMETRY_METHODS) -> (poses, where
    they came from, what to report: how many scans were posed each way)."""
    if method not in ODOMETRY_METHODS:
        raise ScanImportError(f"odometry.method={method!r}: expected one of {', '.join(ODOMETRY_METHODS)}")
    report: dict[str, Any] = {}
    if method in ("auto", "kiss_icp"):
        poses = kiss_icp_odometry(clouds, odometry)
        if method == "kiss_icp":
            return poses, "KISS-ICP odometry", {"posed": {"kiss_icp": len(clouds)}}
        failed = failed_steps(clouds, poses, check, register_drive.steps if register_drive else None)
        report["kiss_icp_failed_steps"] = len(failed)
        steps = len(clouds) - 1
        if len(failed) <= check.max_failed_share * max(steps, 1):
            return poses, "KISS-ICP odometry (checked)", {**report, "posed": {"kiss_icp": len(clouds)}}
        log.info(
            "KISS-ICP's motion is implausible (%d of %d steps fail the check): registration odometry",
            len(failed),
            steps,
        )
    if register_drive is None:
        raise ScanImportError("registration odometry needs a registration pipeline (odometry.registration)")
    poses, summary = register_drive(clouds)
    source = "registration odometry" + (" (KISS-ICP's motion was implausible)" if method == "auto" else "")
    return poses, source, {**report, "posed": summary.get("posed", {}), "registration": summary}


class DriveRegistration:
    """Registration odometry of `odometry.registration` (conf/odometry/auto.yaml) for an import into
    `root` (`RegistrationOdometry`): the weights are loaded when first used
    (a drive KISS-ICP poses never loads them), and a drive's edges are journalled under
    root/odometry/ so a killed import resumes. `key`: what the import records (weights by content)."""

    def __init__(self, settings: dict, root: Path, progress: bool = True):
        from dfgat.files.digests import file_sha1
        from dfgat.pipelines.drive_odometry import DriveOdometrySettings, settings_record
        from dfgat.pipelines.loops import LoopSettings
        from dfgat.weights import weights_path

        settings = dict(settings)
        self.weights = weights_path(settings.pop("weights") or None)
        self.device = str(settings.pop("device"))
        self.loops = checked_dataclass(
            LoopSettings, settings.pop("loops", None), "odometry.registration.loops"
        )
        self.settings = checked_dataclass(DriveOdometrySettings, settings, "odometry.registration")
        if not self.weights.is_file():
            raise FileNotFoundError(f"odometry.registration.weights={self.weights}: no such weights file")
        self.root = Path(root)
        self.progress = progress
        # what the edges depend on (their journal's key); the loop settings choose which edges are
        # registered, not what one edge is, so they are recorded beside it (`record`), not in it
        self.key = {"weights_sha1": file_sha1(self.weights), "settings": settings_record(self.settings)}
        self.record = {**self.key, "loops": asdict(self.loops)}
        self._pipeline: Any = None

    @property
    def pipeline(self) -> Any:
        if self._pipeline is None:
            from dfgat.pipelines.register import DFGATRegistration
            from dfgat.weights import load_weights

            self._pipeline = DFGATRegistration(load_weights(self.weights), device=self.device)
        return self._pipeline

    def _journal(self, clouds: Sequence[np.ndarray]) -> Any:
        from dfgat.pipelines.drive_odometry import edges_journal

        scans = [[len(c), float(np.asarray(c, dtype=np.float64).sum())] for c in clouds]
        journal = edges_journal(self.root / "odometry", {**self.key, "scans": scans})
        journal.path.parent.mkdir(parents=True, exist_ok=True)
        return journal

    def __call__(self, clouds: Sequence[np.ndarray]) -> tuple[np.ndarray, dict]:
        from dfgat.pipelines.drive_odometry import register_drive

        odometry = register_drive(
            lambda i: clouds[i],
            len(clouds),
            self.pipeline,
            self.settings,
            self._journal(clouds),
            self.progress,
            self.loops,
        )
        return odometry.poses, odometry.summary()

    def steps(self, clouds: Sequence[np.ndarray], indices: Sequence[int]) -> dict[int, np.ndarray | None]:
        """Steps i (scan i into scan i-1) registered as the drive's consecutive edges, in the same
        journal: the drive's registration, if it follows, reuses them."""
        from dfgat.pipelines.drive_odometry import register_edges

        wanted = [(int(i), int(i) - 1) for i in indices]
        edges = register_edges(
            lambda i: clouds[i], wanted, self.pipeline, self.settings, self._journal(clouds), self.progress
        )
        return {
            i: (edges[(i, i - 1)].transformation if edges[(i, i - 1)].trusted else None) for i, _ in wanted
        }


@dataclass
class DrivePoser:
    """How an import poses a drive without a poses file (conf/odometry: `method` of ODOMETRY_METHODS,
    KISS-ICP's settings, the check of `auto`, the registration odometry of `registration` and
    `auto`). Called with the drive's clouds -> (poses, where they came from, what to report);
    `record` is what the import's manifest keeps of it (a change of any of it is another import)."""

    method: str
    kiss_icp: KissIcpSettings
    check: OdometryCheck
    registration: RegistrationOdometry | None = None
    registration_key: Mapping[str, Any] | None = None

    @property
    def record(self) -> dict[str, Any]:
        record: dict[str, Any] = {"method": self.method, "kiss_icp": asdict(self.kiss_icp)}
        if self.method == "auto":
            record["check"] = asdict(self.check)
        if self.method != "kiss_icp":
            record["registration"] = dict(self.registration_key or {})
        return record

    def __call__(self, clouds: Sequence[np.ndarray]) -> tuple[np.ndarray, str, dict[str, Any]]:
        return drive_poses(clouds, self.method, self.kiss_icp, self.check, self.registration)


def drive_poser(odometry: Mapping[str, Any], root: Path, progress: bool = True) -> DrivePoser:
    """conf/odometry's mapping (method, kiss_icp, check, registration; unknown keys refused by name)
    -> the DrivePoser of an import into `root` (where registration odometry journals its edges)."""
    method = str(odometry["method"])
    if method not in ODOMETRY_METHODS:
        raise ScanImportError(f"odometry.method={method!r}: expected one of {', '.join(ODOMETRY_METHODS)}")
    registration = (
        DriveRegistration(odometry["registration"], root, progress) if method != "kiss_icp" else None
    )
    return DrivePoser(
        method=method,
        kiss_icp=kiss_icp_settings(odometry["kiss_icp"]),
        check=checked_dataclass(OdometryCheck, odometry["check"], "odometry.check"),
        registration=registration,
        registration_key=registration.record if registration is not None else None,
    )


def kiss_icp_settings(config: Mapping[str, Any] | None) -> KissIcpSettings:
    """A config mapping (`odometry.kiss_icp`) -> KissIcpSettings, unknown keys refused by name."""
    return checked_dataclass(KissIcpSettings, config, "odometry.kiss_icp")
