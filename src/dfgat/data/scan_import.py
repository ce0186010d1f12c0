"""Your own drive in the KITTI layout: a folder of consecutive scans (any format `read_points` reads,
in name order, optional `times.txt`) or a recording (a ROS 1 / ROS 2 bag, an MCAP file, an Ouster
pcap: `dfgat.data.recordings`, one point-cloud topic in message order) and either a poses file of the
user's or poses from LiDAR odometry (KISS-ICP's Python API), written as one KITTI sequence so that
every later stage (pair lists with ICP-refined ground truth, extraction, training, evaluation) reads
it unchanged.

    out_root/sequences/00/velodyne/NNNNNN.bin   the scans as float32 (x, y, z, reflectance)
    out_root/sequences/00/calib.txt             Tr = identity: cam0 is the LiDAR frame
    out_root/sequences/00/times.txt             the folder's times.txt, else 0.1 s apart; a recording's
                                                header stamps, in seconds since the first scan's
    out_root/sequences/00/stamps.txt            a recording's header stamps, integer nanoseconds (exact)
    out_root/poses/00.txt                       LiDAR pose of scan i in the frame of scan 0
    out_root/sequences/00/pairs.jsonl | .csv    the user's ground-truth pairs, when given (then the pair
                                                lists are those pairs, and no odometry runs without poses)
    out_root/import.json                        where it came from (each source file by name, size and
                                                content digest); `complete` once the poses are in
    out_root/.content_hashes.json               the sources' digests, so a resume reads only changed files

A refused import (an unreadable scan, stamps out of order, a recording that is not there) leaves
out_root as it found it; a killed one keeps its scans and resumes.

Poses files: `dfgat.data.pose_files` (KITTI, TUM or 4x4 rows).
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from dfgat.data.folder_lock import holds_folder_lock
from dfgat.data.ground_truth_pairs import PairFileError, read_pairs_file
from dfgat.data.io import PointCloud, PointCloudError, ScanImportError, check_coordinate_range, read_points
from dfgat.data.kitti import write_calibration, write_poses, write_times
from dfgat.data.pose_files import read_pose_file
from dfgat.data.recordings import RecordedScan, Recording, RecordingError, open_recording, recording_kind
from dfgat.data.scan_listing import list_scans, read_timestamps
from dfgat.files.atomic import atomic_write_bytes, atomic_write_text
from dfgat.files.content_hash import CACHE_NAME, ContentHashes
from dfgat.files.digests import file_sha1
from dfgat.files.settings import (
    SettingsMismatchError,
    describe_differences,
    settings_differences,
)
from dfgat.files.undo import undone_on_error
from dfgat.geometry.se3 import invert

log = logging.getLogger(__name__)
MANIFEST = "import.json"
# 2: the odometry's settings under one key, the poser's record; 3: the sources keyed by their content
MANIFEST_FORMAT = "dfgat-import/3"
STAMPS_FILE = "stamps.txt"  # beside times.txt: a recording's header stamps, integer nanoseconds


def _source_fingerprint(scans: Sequence[Path] | Recording, hashes: ContentHashes) -> list[list[Any]]:
    """[name, size, content digest] of each source file (the scans, or the recording's files): a
    source rewritten at the same size is another source, not the import already made."""
    files = scans.files() if isinstance(scans, Recording) else scans
    return [[path.name, path.stat().st_size, hashes.digest(path)] for path in files]


def _source_differences(stored: Any, now: list[list[Any]]) -> str:
    """The files of two source fingerprints that differ, by name (at most five): 'a.bin: another
    file (size or content), b.bin: not there before'."""
    stored_files = {entry[0]: entry[1:] for entry in stored or [] if isinstance(entry, list) and entry}
    now_files = {entry[0]: entry[1:] for entry in now}
    changed = [
        f"{name}: another file (size or content)"
        for name in now_files
        if name in stored_files and stored_files[name] != now_files[name]
    ]
    changed += [f"{name}: not there before" for name in now_files if name not in stored_files]
    changed += [f"{name}: gone" for name in stored_files if name not in now_files]
    more = f" and {len(changed) - 5} more" if len(changed) > 5 else ""
    return ", ".join(changed[:5]) + more


def _read_scan(scan: Path | RecordedScan, index: int, folder: Path, min_points: int) -> PointCloud:
    """Scan `index` of the drive: a file of the folder read, or a recorded scan checked like one."""
    if isinstance(scan, RecordedScan):
        try:
            check_coordinate_range(scan.xyz, f"scan {index} of {folder}")
        except PointCloudError as error:
            raise RecordingError(str(error)) from error
        if len(scan) < min_points:
            raise RecordingError(
                f"scan {index} of {folder}: {len(scan)} valid points, at least {min_points} expected (data.min_points)"
            )
        return PointCloud(xyz=scan.xyz, intensity=scan.intensity)
    try:
        return read_points(scan, min_points=min_points)
    except PointCloudError as error:
        raise ScanImportError(f"scan {index} of {folder}: {error}") from error


def _recording_times(stamps_ns: Sequence[int], recording: Recording) -> np.ndarray:
    """A recording's header stamps (S,) in ns -> (S,) seconds since the first, refused by scan when
    a stamp is not after the one before (KITTI's times.txt increases)."""
    stamps = np.asarray(stamps_ns, dtype=np.int64)
    steps = np.diff(stamps)
    if np.any(steps <= 0):
        k = int(np.argmax(steps <= 0)) + 1
        raise RecordingError(
            f"{recording.path}: scan {k} of topic {recording.topic} is stamped {stamps[k]} ns, not after "
            f"scan {k - 1} ({stamps[k - 1]} ns); the header stamps of a drive must increase"
        )
    return (stamps - stamps[0]) / 1e9


class DrivePoser(Protocol):
    """What poses a drive that comes without a poses file (dfgat.pipelines.odometry.DrivePoser: KISS-ICP,
    its check, registration odometry): the drive's clouds -> (poses (S, 4, 4) in the first scan's
    frame, where they came from, what to report). `record`: what the manifest keeps of its settings."""

    @property
    def record(self) -> Mapping[str, Any]: ...

    def __call__(self, clouds: Sequence[np.ndarray]) -> tuple[np.ndarray, str, dict[str, Any]]: ...


def _open_source(
    folder: Path, topic: str | None, meta: str | Path | None
) -> tuple[Sequence[Path] | Recording, Recording | None, np.ndarray | None]:
    """(the scans in order, the recording when `folder` is one, the scans' times when the folder
    gives them: a recording's come from its stamps as its scans are read)."""
    recording = open_recording(folder, topic=topic, meta=meta) if recording_kind(folder) else None
    scans = recording if recording is not None else list_scans(folder)
    if recording is not None and len(recording) < 2:
        raise RecordingError(
            f"{folder}: {len(recording)} scan(s) on topic {recording.topic}; a drive needs at least 2"
        )
    times = read_timestamps(folder, len(scans)) if recording is None else None
    return scans, recording, times


def _import_settings(
    folder: Path,
    out_root: Path,
    scans: Sequence[Path] | Recording,
    recording: Recording | None,
    poses: str | Path | None,
    pose_format: str,
    min_points: int,
    pose_drive: DrivePoser | None,
    pairs: Path | None,
) -> dict[str, Any]:
    """What the import is made of and from, as its manifest records it: the sources by content,
    the poses file by content, the odometry's record, the recording's topic, the pairs file."""
    # the digests are remembered beside the import (not in the user's folder), keyed by size and mtime
    hashes = ContentHashes(out_root / CACHE_NAME)
    settings: dict[str, Any] = {
        "source": str(folder.resolve()),
        "scans": _source_fingerprint(scans, hashes),
        # the poses file by its content too: rewritten in place, it is other poses
        "poses": {
            "path": str(Path(poses).expanduser().resolve()),
            "sha1": file_sha1(Path(poses).expanduser()),
        }
        if poses
        else "odometry",
        "pose_format": pose_format,
        "min_points": int(min_points),
    }
    if pose_drive is not None:  # the odometry's method and everything it reads
        settings["odometry"] = dict(pose_drive.record)
    if recording is not None:
        settings["recording"] = {"kind": recording.kind, "topic": recording.topic}
    if pairs is not None:
        settings["pairs"] = {"path": str(pairs.resolve()), "sha1": file_sha1(pairs)}
        if not poses:
            settings["poses"] = "none (ground-truth pairs given)"
    hashes.save()
    return settings


def _earlier_import(out_root: Path, settings: dict[str, Any]) -> dict[str, Any] | None:
    """The summary of a complete earlier import of the same sources and settings in `out_root`
    (None: none, or one left half-done, to resume); another import there is refused by name."""
    manifest_path = out_root / MANIFEST
    if not manifest_path.is_file():
        return None
    stored = json.loads(manifest_path.read_text())
    if stored.get("format") != MANIFEST_FORMAT:
        raise SettingsMismatchError(
            f"{manifest_path}: an import by an earlier dfgat (format {stored.get('format', 'none')}, "
            f"expected {MANIFEST_FORMAT}); remove {out_root} and import the drive again"
        )
    differences = settings_differences(stored.get("settings", {}), settings)
    if differences:
        described = []
        if "scans" in differences:
            described.append(f"scans: {_source_differences(*differences.pop('scans'))}")
        if differences:
            described.append(describe_differences(differences))
        raise SettingsMismatchError(
            f"{out_root}: holds an import of other scans or settings ({'; '.join(described)}); "
            "import into another folder (another data.drive name) or remove it"
        )
    return stored["summary"] if stored.get("complete") else None


def _convert_scans(
    scans: Sequence[Path] | Recording,
    folder: Path,
    velodyne: Path,
    min_points: int,
    keep_points: bool,
    progress: bool,
) -> tuple[list[np.ndarray], list[int]]:
    """Write every scan not written before as velodyne/NNNNNN.bin -> (the clouds' points when
    `keep_points`, for the odometry; every scan's stamp when the source is a recording)."""
    from tqdm import tqdm

    clouds, stamps_ns = [], []
    for index, scan in enumerate(tqdm(scans, desc="scans", unit="scan", disable=not progress)):
        target = velodyne / f"{index:06d}.bin"
        if isinstance(scan, RecordedScan):  # every scan's stamp, the ones written before too
            stamps_ns.append(scan.stamp_ns)
        if target.is_file() and not keep_points:
            continue  # converted by an earlier run, and no odometry needs its points
        cloud = _read_scan(scan, index, folder, min_points)
        if not target.is_file():
            intensity = cloud.intensity if cloud.intensity is not None else np.zeros(len(cloud.xyz))
            rows = np.concatenate([cloud.xyz, np.asarray(intensity, dtype=np.float32)[:, None]], axis=1)
            atomic_write_bytes(target, rows.astype("<f4").tobytes())
        if keep_points:
            clouds.append(cloud.xyz)
    return clouds, stamps_ns


def _copy_pairs(pairs: Path, sequence_dir: Path) -> None:
    """The user's ground-truth pairs file beside the scans, under the name the readers look for."""
    name = (
        "pairs.jsonl"
        if pairs.suffix == ".jsonl"
        else f"pairs{pairs.suffix if pairs.suffix in ('.csv', '.tsv') else '.txt'}"
    )
    atomic_write_bytes(sequence_dir / name, pairs.read_bytes())


# a refused import (a scan stamped out of order, one without points, a missing recording) leaves
# `out_root` as it was: no manifest, scans or lock of its own; a killed one keeps its scans, to resume
@undone_on_error("out_root", errors=(ValueError, OSError))
@holds_folder_lock("out_root", "dfgat-pairs (scan import)")
def import_scan_folder(
    folder: str | Path,
    out_root: str | Path,
    poses: str | Path | None = None,
    pose_format: str = "auto",
    min_points: int = 100,
    progress: bool = True,
    pairs: str | Path | None = None,
    pose_drive: DrivePoser | None = None,
    topic: str | None = None,
    meta: str | Path | None = None,
) -> dict[str, Any]:
    """Import one drive (module docstring) as sequence 00 of a KITTI root. Resumable: scans already
    converted are kept, and a complete import with the same source and settings is reused; another
    source or settings are refused by name. Poses: the user's file when given (one pose per scan,
    re-expressed in the first scan's frame), else none when the user gives ground-truth `pairs` (a
    pairs file, `dfgat.data.ground_truth_pairs`; copied beside the scans, every row checked first),
    else `pose_drive`'s (odometry: dfgat.pipelines.odometry.drive_poser). `folder` may be a recording
    instead (`dfgat.data.recordings`; `topic` picks its point-cloud topic, `meta` is an Ouster pcap's
    metadata .json): read whole on every run, its scans already written kept. Returns a summary.
    In order: open the source, check it against an earlier import's manifest, convert, pose."""
    folder, out_root = Path(folder).expanduser(), Path(out_root).expanduser()
    scans, recording, times = _open_source(folder, topic, meta)
    run_odometry = not poses and not pairs
    if run_odometry and pose_drive is None:
        raise ScanImportError(
            f"{folder}: no poses file, no ground-truth pairs and no odometry to pose the drive; give "
            "data.poses=FILE or data.pairs=FILE, or let conf/odometry pose it"
        )
    user_poses = read_pose_file(poses, pose_format) if poses else None  # refused here, before any write
    if pairs:
        pairs = Path(pairs).expanduser()
        try:
            num_given = len(read_pairs_file(pairs, num_scans=len(scans)))
        except PairFileError as error:
            raise ScanImportError(f"data.pairs: {error}") from error
    settings = _import_settings(
        folder,
        out_root,
        scans,
        recording,
        poses,
        pose_format,
        min_points,
        pose_drive if run_odometry else None,
        Path(pairs) if pairs else None,
    )
    earlier = _earlier_import(out_root, settings)
    if earlier is not None:
        return {**earlier, "reused": True}
    manifest_path = out_root / MANIFEST
    sequence_dir = out_root / "sequences" / "00"
    velodyne = sequence_dir / "velodyne"
    velodyne.mkdir(parents=True, exist_ok=True)
    (out_root / "poses").mkdir(exist_ok=True)
    atomic_write_text(
        manifest_path,
        json.dumps({"format": MANIFEST_FORMAT, "settings": settings, "complete": False}, indent=2),
    )

    if user_poses is not None and len(user_poses) != len(scans):
        raise ScanImportError(f"{poses}: {len(user_poses)} poses for the {len(scans)} scans of {folder}")
    started = time.perf_counter()
    clouds, stamps_ns = _convert_scans(scans, folder, velodyne, min_points, run_odometry, progress)
    if recording is not None:
        times = _recording_times(stamps_ns, recording)
        atomic_write_text(sequence_dir / STAMPS_FILE, "".join(f"{stamp}\n" for stamp in stamps_ns))
    lidar_poses: np.ndarray | None = None
    if user_poses is not None:
        lidar_poses = invert(user_poses[0]) @ user_poses  # in the frame of the first scan
        source = f"poses file {poses}"
    elif run_odometry:
        lidar_poses, source, odometry_report = pose_drive(clouds)
    else:
        source = "none (ground-truth pairs given)"
    # Tr = identity: cam0 is the LiDAR frame, so KITTI's cam0 poses are the LiDAR poses
    write_calibration(sequence_dir / "calib.txt", [np.eye(4)[:3]] * 4, np.eye(4))
    write_times(sequence_dir / "times.txt", times)
    summary: dict[str, Any] = {"root": str(out_root), "scans": len(scans), "poses": source}
    if run_odometry:
        summary.update(odometry_report)
    if lidar_poses is not None:
        write_poses(out_root / "poses" / "00.txt", lidar_poses)
        steps = np.linalg.norm(np.diff(lidar_poses[:, :3, 3], axis=0), axis=1)
        summary["path_length_m"] = float(steps.sum())
    if pairs:
        _copy_pairs(Path(pairs), sequence_dir)
        summary["given_pairs"] = num_given
    summary["seconds"] = time.perf_counter() - started
    atomic_write_text(
        manifest_path,
        json.dumps(
            {"format": MANIFEST_FORMAT, "settings": settings, "complete": True, "summary": summary}, indent=2
        ),
    )
    log.info("imported %d scans of %s (poses: %s) into %s", len(scans), folder, source, out_root)
    return {**summary, "reused": False}
