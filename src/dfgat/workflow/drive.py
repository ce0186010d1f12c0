"""A whole drive registered end to end: a folder of scans or a recording imported into the KITTI
layout, every scan posed by registration odometry (dfgat + ICP, a pose graph where edges disagree),
and the trajectory written in KITTI and TUM formats with a bird's-eye picture of the map. Resumable:
the import keeps the scans it converted and the edges it registered.

    OUT/kitti/            the drive in the KITTI layout (sequence 00; poses/00.txt)
    OUT/poses_kitti.txt   LiDAR pose of every scan in the first scan's frame, 12 values a line
    OUT/poses_tum.txt     the same as `timestamp tx ty tz qx qy qz qw` (the scans' own stamps)
    OUT/map.png           the scans placed with the poses, seen from above, the trajectory on top
                          and the loop closures kept as lines between the scans they join
    OUT/map.ply           the whole map: every scan placed with its pose, voxelised at 0.2 m
    OUT/summary.json      how each scan was posed, the path length, the seconds taken; `trusted`
                          false when a scan was posed by an untrusted edge (posed.untrusted of them)

OUT is held by one run at a time (a second is refused naming the first), and a folder holding any of
these outputs that no drive run wrote (no OUT/kitti import beside them: the user's own poses, say)
is refused unless `force`.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from dfgat.data.folder_lock import folder_lock
from dfgat.data.kitti import KittiOdometry, write_poses, write_tum_poses
from dfgat.data.scan_import import MANIFEST, STAMPS_FILE
from dfgat.files.atomic import atomic_write_text
from dfgat.files.undo import folder_undone_on_error
from dfgat.geometry.se3 import apply, invert

OUTPUTS = ("poses_kitti.txt", "poses_tum.txt", "map.png", "map.ply", "summary.json")
MAP_VOXEL_M = 0.2


def write_map(drive: KittiOdometry, poses: np.ndarray, path: Path, voxel: float = MAP_VOXEL_M) -> Path:
    """Every scan of `drive` placed with `poses` (S, 4, 4), voxelised at `voxel` metres as it is
    added (the map of a long drive never holds all its points at once), written as a PLY file."""
    import open3d as o3d

    from dfgat.geometry.registration import to_open3d

    merged = o3d.geometry.PointCloud()
    for index, pose in enumerate(poses):
        merged += to_open3d(apply(pose, drive.read_scan(index).xyz.astype(np.float64)))
        if index % 20 == 19 or index == len(poses) - 1:
            merged = merged.voxel_down_sample(voxel)
    # Open3D writes by file name (the format from its suffix): a file beside the target, renamed
    # over it once whole, so a kill never leaves half a map under the map's name
    staged = path.with_name(f".{path.stem}.writing{path.suffix}")
    if not o3d.io.write_point_cloud(str(staged), merged):
        staged.unlink(missing_ok=True)
        raise OSError(f"{path}: Open3D could not write the map")
    staged.replace(path)
    return path


def check_outputs_are_ours(out: Path, force: bool) -> None:
    """Refuse `out` when it holds an output name that an earlier drive run did not write there (the
    run's import, OUT/kitti/import.json, marks the folder as a drive run's), unless `force`."""
    existing = [name for name in OUTPUTS if (out / name).exists()]
    if existing and not force and not (out / "kitti" / MANIFEST).is_file():
        raise ValueError(
            f"{out}: holds {', '.join(existing)}, not written by a dfgat-register --drive run; pass --force "
            "to overwrite them, or choose another --out"
        )


def scan_stamps(sequence_dir: Path, times: np.ndarray) -> np.ndarray:
    """Each scan's stamp in seconds: the recording's own (stamps.txt, nanoseconds) when imported
    from one, else the KITTI times."""
    stamps = Path(sequence_dir) / STAMPS_FILE
    if stamps.is_file():
        return np.loadtxt(stamps, dtype=np.int64, ndmin=1) / 1e9
    return np.asarray(times, dtype=np.float64)


def register_whole_drive(
    source: str | Path,
    out: str | Path,
    odometry: dict[str, Any],
    topic: str | None = None,
    meta: str | Path | None = None,
    map_scans: int = 30,
    min_points: int = 100,
    progress: bool = True,
    force: bool = False,
) -> dict[str, Any]:
    """Register the drive at `source` (a folder of scans, or a recording `topic` / `meta` select in)
    into `out` (module docstring) with `odometry` (conf/odometry/auto.yaml's mapping; its method
    is used as given: registration, auto or kiss_icp). Returns the summary written to summary.json.
    A refused drive (a bad scan, a busy or foreign `out`) leaves `out` as it found it."""
    out = Path(out).expanduser()
    check_outputs_are_ours(out, force)
    # FolderInUseError is not undone: the files are the other run's
    with (
        folder_undone_on_error(out, errors=(ValueError, OSError)),
        folder_lock(out, "dfgat-register --drive"),
    ):
        return _register_whole_drive(source, out, odometry, topic, meta, map_scans, min_points, progress)


def _register_whole_drive(
    source: str | Path,
    out: Path,
    odometry: dict[str, Any],
    topic: str | None,
    meta: str | Path | None,
    map_scans: int,
    min_points: int,
    progress: bool,
) -> dict[str, Any]:
    from dfgat.data.scan_import import import_scan_folder
    from dfgat.pipelines.odometry import drive_poser
    from dfgat.viz.birdseye import render_birds_eye

    root = out / "kitti"
    imported = import_scan_folder(
        source,
        root,
        min_points=min_points,
        progress=progress,
        pose_drive=drive_poser(odometry, root, progress),
        topic=topic,
        meta=meta,
    )
    drive = KittiOdometry(root)[0]
    poses = invert(drive.lidar_poses[0]) @ drive.lidar_poses
    write_poses(out / "poses_kitti.txt", poses)
    write_tum_poses(out / "poses_tum.txt", scan_stamps(drive.directory, drive.times), poses)
    loops = [tuple(pair) for pair in (imported.get("registration") or {}).get("loop_edges", [])]
    render_birds_eye(root, 0, out / "map.png", scans=min(map_scans, len(poses)), links=loops)
    write_map(drive, poses, out / "map.ply")
    summary = {
        **{k: v for k, v in imported.items() if k != "reused"},
        "source": str(source),
        "outputs": {name: str(out / name) for name in OUTPUTS[:4]},
    }
    # a scan posed by an edge that failed the trust rule (too few inliers: random points, unrelated
    # scans) has a pose that cannot be trusted: the poses are written, the run ends with status 3
    summary["trusted"] = not imported.get("posed", {}).get("untrusted", 0)
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2, default=str))
    return summary
