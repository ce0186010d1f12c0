"""Ground truth for your own drive, checked on the shared real dev drives with their poses removed:
odometry over each drive's scans as `dfgat-pairs data=own` runs it (`--odometry`: auto, kiss_icp or
registration, conf/odometry), then each recorded pair's relative pose refined by ICP as
`protocol=own_drive` does, against the drive's shipped ICP-refined T_i_j.

    python bench/own_drive_poses.py                       # every drive under ../shared/data/real/dev
    python bench/own_drive_poses.py --max-pairs 30
    python bench/own_drive_poses.py --max-pairs 30 --drives balm_os0_indoor --odometry registration

Prints per drive: scans, odometry seconds, pairs compared, pairs the protocol would drop (and why),
and the median / 90th percentile translation (cm) and rotation (deg) differences of the kept pairs.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

from dfgat.data.kitti import KittiOdometry
from dfgat.data.pairs import IcpSettings, icp_drop_reason
from dfgat.data.scan_import import import_scan_folder
from dfgat.geometry.registration import icp
from dfgat.geometry.se3 import invert
from dfgat.metrics.registration import transform_errors
from dfgat.pipelines.odometry import ODOMETRY_METHODS, drive_poser
from dfgat.workflow.stages import shipped_odometry

DEV = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "real" / "dev"
PROTOCOL = Path(__file__).resolve().parents[1] / "conf" / "protocol" / "own_drive.yaml"


def shipped_pairs(folder: Path, min_fitness: float) -> list[tuple[int, int, np.ndarray]]:
    pairs = []
    for line in (folder / "pairs.jsonl").read_text().splitlines():
        row = json.loads(line)
        fitness = row.get("fit03", row.get("fitness", 1.0))
        if fitness >= min_fitness:
            transform = np.eye(4)
            transform[:3, :4] = np.array(row["T_i_j"]).reshape(3, 4)
            pairs.append((int(row["i"]), int(row["j"]), transform))
    return pairs


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--dev", type=Path, default=DEV)
    parser.add_argument("--max-pairs", type=int, default=0, help="per drive, evenly spaced; 0 = all")
    parser.add_argument("--max-range", type=float, default=100.0, help="KISS-ICP max_range (voxel = 1 %%)")
    parser.add_argument("--drives", nargs="*", default=None, help="only these drives")
    parser.add_argument("--odometry", choices=ODOMETRY_METHODS, default="auto", help="conf/odometry's method")
    args = parser.parse_args()
    if not args.dev.is_dir():
        print(f"skipped: {args.dev} is absent")
        return 0
    icp_cfg = OmegaConf.to_container(OmegaConf.load(PROTOCOL).icp)
    settings = IcpSettings(**icp_cfg)
    print(f"ICP as protocol=own_drive: {icp_cfg}")
    print(
        f"{'drive':<20} {'scans':>5} {'odo s':>6} {'pairs':>5} {'dropped':>8} {'med cm':>7} {'p90 cm':>7} {'med deg':>8} {'p90 deg':>8}"
    )
    for folder in sorted(p for p in args.dev.iterdir() if (p / "pairs.jsonl").is_file()):
        if args.drives and folder.name not in args.drives:
            continue
        pairs = shipped_pairs(folder, 0.3)
        if args.max_pairs and len(pairs) > args.max_pairs:
            pairs = [pairs[int(k)] for k in np.linspace(0, len(pairs) - 1, args.max_pairs)]
        with tempfile.TemporaryDirectory() as scratch:
            started = time.perf_counter()
            odometry = shipped_odometry(args.odometry)
            odometry["kiss_icp"]["max_range"] = args.max_range
            root = Path(scratch) / "kitti"
            summary = import_scan_folder(
                folder, root, progress=False, pose_drive=drive_poser(odometry, root, progress=False)
            )
            odometry_s = time.perf_counter() - started
            drive = KittiOdometry(Path(scratch) / "kitti")[0]
            errors, dropped = [], {}
            for i, j, truth in pairs:
                start = invert(drive.lidar_poses[i]) @ drive.lidar_poses[j]
                result = icp(
                    drive.read_scan(j).xyz,
                    drive.read_scan(i).xyz,
                    init=start,
                    max_correspondence_distance=settings.max_correspondence_distance,
                    max_iteration=settings.max_iteration,
                    voxel_size=settings.voxel_size,
                    method=settings.method,
                )
                reason = icp_drop_reason(settings, result.fitness, start, result.transformation)
                if reason:
                    dropped[reason] = dropped.get(reason, 0) + 1
                    continue
                errors.append(transform_errors(result.transformation, truth))
        e = np.array(errors) if errors else np.full((1, 2), np.nan)
        print(
            f"{folder.name:<20} {summary['scans']:>5} {odometry_s:>6.1f} {len(pairs):>5} "
            f"{sum(dropped.values()):>3} {str(dropped or ''):<4} {100 * np.median(e[:, 0]):>7.2f} "
            f"{100 * np.percentile(e[:, 0], 90):>7.2f} {np.median(e[:, 1]):>8.3f} {np.percentile(e[:, 1], 90):>8.3f}"
            f"  poses: {summary['poses']}, posed {summary.get('posed')}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
