"""A synthetic drive written as a ROS 2 bag, imported and registered end to end (`dfgat-register
--drive`'s workflow with registration odometry): the trajectory error against the drive's true poses.

    python bench/recording_drive.py                          # synthetic_mini drive 0, 60 frames, every 3rd
    python bench/recording_drive.py --sequence 3 --frames 90 --every 3 --kind mcap

Prints the scans, the path length, the absolute trajectory error (ATE: RMSE of the scan positions
in the first scan's frame, and after the best rigid alignment), the ATE as a share of the path, the
largest rotation error, how each scan was posed and the seconds taken. The drive is synthesised in
a temporary folder (nothing is read from ../shared).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

from dfgat.cli.common import PACKAGE_CONFIG_DIR
from dfgat.data.kitti import KittiOdometry, read_poses
from dfgat.data.recording_export import EXPORT_KINDS, export_drive
from dfgat.data.synthetic.generate import generate_dataset
from dfgat.geometry.registration import weighted_kabsch
from dfgat.geometry.se3 import apply, invert, rotation_angle_deg
from dfgat.workflow.drive import register_whole_drive
from dfgat.workflow.stages import shipped_odometry


def synthesise(root: Path, sequence: int, frames: int) -> None:
    """One drive of data=synthetic_mini's scenes and sensor (dfgat-synth's config), `frames` long."""
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(PACKAGE_CONFIG_DIR), version_base=None):
        cfg = compose("synth", ["data=synthetic_mini"])
    generate_dataset(
        root=root,
        sequences=[sequence],
        frames_per_sequence=frames,
        seed=int(cfg.data.generator.seed),
        sensor_cfg=OmegaConf.to_container(cfg.sensor, resolve=True),
        scene_cfg=OmegaConf.to_container(cfg.data.generator.scene, resolve=True),
        motion_skew=False,
        progress=False,
    )


def trajectory_errors(estimate: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    """(S, 4, 4) poses in the first scan's frame -> ATE (m) as given and after the best rigid
    alignment of the positions, and the largest rotation error (deg)."""
    error = np.linalg.norm(estimate[:, :3, 3] - truth[:, :3, 3], axis=1)
    alignment = weighted_kabsch(estimate[:, :3, 3], truth[:, :3, 3], np.ones(len(truth)))
    aligned = np.linalg.norm(apply(alignment, estimate[:, :3, 3]) - truth[:, :3, 3], axis=1)
    rotation = [rotation_angle_deg(e[:3, :3].T @ t[:3, :3]) for e, t in zip(estimate, truth)]
    return {
        "ate_m": float(np.sqrt(np.mean(error**2))),
        "ate_aligned_m": float(np.sqrt(np.mean(aligned**2))),
        "max_rotation_deg": float(max(rotation)),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sequence", type=int, default=0, help="the synthetic drive's seed offset")
    parser.add_argument("--frames", type=int, default=60, help="frames synthesised (10 Hz)")
    parser.add_argument("--every", type=int, default=3, help="every n-th frame goes into the bag")
    parser.add_argument("--kind", choices=EXPORT_KINDS, default="rosbag2")
    parser.add_argument("--odometry", choices=("registration", "auto"), default="registration")
    parser.add_argument("--keep", type=Path, default=None, help="work here instead of a temporary folder")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        work = args.keep or Path(scratch)
        root = work / "synthetic"
        if not (root / "sequences").is_dir():
            synthesise(root, args.sequence, args.frames)
        drive = KittiOdometry(root)[args.sequence]
        recording = work / (
            "drive.mcap" if args.kind == "mcap" else "drive.bag" if args.kind == "rosbag1" else "drive_bag"
        )
        if not recording.exists():
            export_drive(drive.directory, recording, args.kind, every=args.every)
        odometry = shipped_odometry(args.odometry)
        started = time.perf_counter()
        summary = register_whole_drive(recording, work / "registered", odometry, progress=False)
        seconds = time.perf_counter() - started
        frames = list(range(0, len(drive), args.every))
        truth = invert(drive.lidar_poses[frames[0]]) @ drive.lidar_poses[frames]
        estimate = read_poses(work / "registered" / "poses_kitti.txt")
        path = float(np.linalg.norm(np.diff(truth[:, :3, 3], axis=0), axis=1).sum())
        errors = trajectory_errors(estimate, truth)
    steps = np.linalg.norm(np.diff(truth[:, :3, 3], axis=0), axis=1)
    print(
        f"{args.kind}: {len(frames)} scans of synthetic drive {args.sequence} (every {args.every}th of "
        f"{args.frames} frames, {steps.mean():.2f} m apart), path {path:.1f} m"
    )
    print(
        f"ATE {100 * errors['ate_m']:.1f} cm ({100 * errors['ate_m'] / path:.2f} % of the path), aligned "
        f"{100 * errors['ate_aligned_m']:.1f} cm ({100 * errors['ate_aligned_m'] / path:.2f} %), largest "
        f"rotation error {errors['max_rotation_deg']:.3f} deg"
    )
    print(f"posed: {summary['poses']}, {summary.get('posed')}; {seconds:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
