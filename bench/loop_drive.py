"""Loop closures on drives that come back (issue 32): dfgat's registration odometry with and without
its loops, against KISS-ICP alone and KISS-SLAM, on synthetic drives with ground-truth poses.

    python bench/loop_drive.py --route out_and_back --sensor vlp16 --frames 1200
    python bench/loop_drive.py --route circuit --sensor vlp16 --frames 1200 --seed 3
    python bench/loop_drive.py --route random --frames 300          # a drive without revisits planned

Each drive is synthesised once (`dfgat-synth data=synthetic data.generator.route=ROUTE`, 10 scans a
second, under data/loop_drives/NAME), then posed four ways:
  kiss_icp      KISS-ICP over every scan (a stream, as it expects)
  kiss_slam     KISS-SLAM over every scan (KISS-ICP, local maps, MapClosures loop detection, a pose
                graph): its own virtual environment (.venv-kiss-slam, made on first use: it pins
                an older numpy than dfgat's), run as a subprocess
  dfgat         registration odometry on every --keyframe-every-th scan (dfgat + ICP to the two before
                each, its pose graph), loops off (`odometry.registration.loops.enabled=false`)
  dfgat_loops   the same with loops on (the edges registered above reused from the journal)
Errors on the keyframes, every estimate and the truth in the first keyframe's frame: ATE (RMSE of
the positions after the rigid alignment that minimises it, as % of the path), relative pose error
between consecutive keyframes (median cm and deg), seconds; and for dfgat_loops the loops kept
against the true revisits (keyframes the candidate rule would pair by the true poses): recall, and
the kept loop edges whose pose is off the truth by more than 0.5 m or 2 deg (wrong ones). A table
in Markdown, OUT/NAME/results.json, and the maps seen from above (OUT/NAME/map_chain.png, and
map_loops.png with the kept loop edges drawn). Run again, a drive keeps its KISS poses and dfgat's chain (and
their seconds); dfgat's loops are searched afresh.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
SLAM_VENV = REPO / ".venv-kiss-slam"
SLAM_RUNNER = Path(__file__).with_name("kiss_slam_poses.py")


# a street of facades alone (no parked cars, trees or bushes), where registration slides along it
FEATURE_POOR = {
    "parked_car_probability": 0.0,
    "street_tree_probability": 0.0,
    "yard_tree_density_per_ha": 0.0,
    "bush_density_per_ha": 0.0,
}


@dataclass(frozen=True)
class LoopDrive:
    """One synthetic drive of this bench: what `dfgat-synth` is given, and its folder name under
    data/loop_drives/ (and its results' under --out)."""

    route: str
    sensor: str
    frames: int
    seed: int
    feature_poor: bool
    range_noise: float | None
    motion_skew: bool = False

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> LoopDrive:
        """The drive the bench's --route, --sensor, ... options name (--motion-skew where it has one)."""
        return cls(
            args.route,
            args.sensor,
            args.frames,
            args.seed,
            args.feature_poor,
            args.range_noise,
            getattr(args, "motion_skew", False),
        )

    @property
    def name(self) -> str:
        name = f"{self.route}_{self.sensor}_{self.frames}_s{self.seed}"
        name += "_poor" if self.feature_poor else ""
        name += f"_noise{self.range_noise:g}" if self.range_noise is not None else ""
        return name + ("_skew" if self.motion_skew else "")

    @property
    def root(self) -> Path:
        return REPO / "data" / "loop_drives" / self.name


def synthesise(drive: LoopDrive) -> Path:
    """dfgat-synth the drive into `drive.root` (scans already written are kept) -> that root."""
    command = [
        str(BIN / "dfgat-synth"),
        "data=synthetic",
        f"sensor={drive.sensor}",
        f"data.root={drive.root}",
        "data.sequences=[0]",
        f"data.generator.frames_per_sequence={drive.frames}",
        f"data.generator.route={drive.route}",
        f"data.generator.seed={drive.seed}",
        "birds_eye_png=false",
        f"hydra.run.dir={REPO / 'logs' / 'loops' / drive.name / 'synth'}",
    ]
    if drive.feature_poor:
        command += [f"+data.generator.scene.{key}={value}" for key, value in FEATURE_POOR.items()]
    if drive.range_noise is not None:
        command.append(f"sensor.range_noise_std={drive.range_noise}")
    if drive.motion_skew:
        command.append("data.generator.motion_skew=true")
    subprocess.run(command, check=True, cwd=REPO)
    return drive.root


def aligned_ate(estimate: np.ndarray, truth: np.ndarray) -> float:
    """RMSE (m) of the positions after the rigid motion (Kabsch, no scale) that fits them best."""
    a, b = estimate[:, :3, 3], truth[:, :3, 3]
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    u, _, vt = np.linalg.svd((a - ca).T @ (b - cb))
    d = np.sign(np.linalg.det(vt.T @ u.T))
    rotation = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    moved = (rotation @ (a - ca).T).T + cb
    return float(np.sqrt(np.mean(np.sum((moved - b) ** 2, axis=1))))


def relative_errors(estimate: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """Median (cm, deg) of the relative poses between consecutive keyframes against the truth's."""
    from dfgat.geometry.se3 import invert, pose_difference

    gaps = [
        pose_difference(invert(estimate[k]) @ estimate[k + 1], invert(truth[k]) @ truth[k + 1])
        for k in range(len(truth) - 1)
    ]
    metres, degrees = np.median(np.array(gaps), axis=0)
    return 100.0 * float(metres), float(degrees)


def kiss_slam_poses(velodyne: Path, out: Path) -> np.ndarray:
    """KISS-SLAM's poses of every scan, from its own environment."""
    python = SLAM_VENV / "bin" / "python"
    if not python.is_file():
        subprocess.run([sys.executable, "-m", "venv", str(SLAM_VENV)], check=True)
        subprocess.run([str(python), "-m", "pip", "install", "--quiet", "kiss-slam>=0.0.2"], check=True)
    subprocess.run([str(python), str(SLAM_RUNNER), str(velodyne), str(out)], check=True)
    return np.load(out)


def dfgat_poses(
    keyframes: Path, root: Path, loops: bool, journal_from: Path | None
) -> tuple[np.ndarray, dict]:
    """Registration odometry of the keyframe folder (imported into `root`), loops on or off; the
    edges of an earlier import (`journal_from`) reused."""
    from dfgat.data.kitti import KittiOdometry
    from dfgat.data.scan_import import import_scan_folder
    from dfgat.geometry.se3 import invert
    from dfgat.pipelines.odometry import drive_poser
    from dfgat.workflow.stages import shipped_odometry

    odometry = shipped_odometry("registration")
    odometry["registration"]["loops"]["enabled"] = loops
    if journal_from is not None and not (root / "odometry").exists():
        (root / "odometry").mkdir(parents=True)
        shutil.copy(journal_from / "odometry" / "edges.jsonl", root / "odometry" / "edges.jsonl")
    summary = import_scan_folder(
        keyframes, root, progress=False, pose_drive=drive_poser(odometry, root, False)
    )
    poses = KittiOdometry(root)[0].lidar_poses
    return invert(poses[0]) @ poses, summary


def loop_settings():
    from dfgat.pipelines.loops import LoopSettings
    from dfgat.workflow.stages import shipped_odometry

    return LoopSettings(**shipped_odometry("registration")["registration"]["loops"])


def true_revisits(truth: np.ndarray) -> set[int]:
    """The keyframes the loop candidate rule (conf/odometry/auto.yaml) pairs by the true poses."""
    from dfgat.pipelines.loops import revisit_candidates

    return {source for source, _ in revisit_candidates(truth, loop_settings())}


def judge_loops(summary: dict, truth: np.ndarray, revisits: set[int]) -> dict:
    from dfgat.geometry.se3 import invert, pose_difference
    from dfgat.pipelines.loops import travelled

    registration = summary.get("registration", {})
    kept = [tuple(pair) for pair in registration.get("loop_edges", [])]
    wrong = 0
    edges = {}
    edges_file = Path(summary["root"]) / "odometry" / "edges.jsonl"
    for line in edges_file.read_text().splitlines()[1:]:
        record = json.loads(line)
        edges[(record["source"], record["target"])] = np.array(record["transformation"])
    for source, target in kept:
        metres, degrees = pose_difference(edges[(source, target)], invert(truth[target]) @ truth[source])
        wrong += metres > 0.5 or degrees > 2.0
    # a true revisit is closed when a kept loop leaves from a keyframe near it (the candidates are
    # `spacing` keyframes and `spacing_m` metres apart from the first that qualifies, by the chain's
    # poses, not the truth's)
    settings = loop_settings()
    distance = travelled(truth)
    closed = {
        i
        for i in revisits
        if any(
            abs(source - i) < settings.spacing or abs(distance[source] - distance[i]) < settings.spacing_m
            for source, _ in kept
        )
    }
    return {
        **registration.get("loops", {}),
        "true_revisits": len(revisits),
        "recall": 100.0 * len(closed) / len(revisits) if revisits else float("nan"),
        "wrong_kept": int(wrong),
    }


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--route", default="out_and_back", choices=("random", "out_and_back", "circuit"))
    parser.add_argument("--sensor", default="vlp16")
    parser.add_argument("--frames", type=int, default=1200, help="scans at 10 Hz (1,200: about 1 km)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--keyframe-every", type=int, default=5, help="dfgat poses every N-th scan")
    parser.add_argument("--feature-poor", action="store_true", help="streets of facades alone")
    parser.add_argument("--range-noise", type=float, help="the sensor's range noise (m, 1 sigma)")
    parser.add_argument(
        "--motion-skew",
        action="store_true",
        help="scans not deskewed: each column fired from the pose at its time in the 0.1 s sweep",
    )
    parser.add_argument("--skip-kiss-slam", action="store_true")
    parser.add_argument("--out", type=Path, default=REPO / "logs" / "loops")
    args = parser.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "2")
    from dfgat.data.kitti import KittiOdometry
    from dfgat.geometry.se3 import invert
    from dfgat.pipelines.odometry import kiss_icp_odometry

    loop_drive = LoopDrive.from_args(args)
    name = loop_drive.name
    out_name = name + (f"_kf{args.keyframe_every}" if args.keyframe_every != 5 else "")
    out = args.out / out_name  # the drive is synthesised once (`name`), posed per keyframe spacing
    out.mkdir(parents=True, exist_ok=True)
    root = synthesise(loop_drive)
    drive = KittiOdometry(root)[0]
    truth_all = invert(drive.lidar_poses[0]) @ drive.lidar_poses
    frames = np.arange(0, len(drive), args.keyframe_every)
    truth = invert(truth_all[frames[0]]) @ truth_all[frames]
    path = float(np.linalg.norm(np.diff(truth[:, :3, 3], axis=0), axis=1).sum())
    keyframes = out / "keyframes"
    keyframes.mkdir(exist_ok=True)
    for k, frame in enumerate(frames):
        target = keyframes / f"{k:06d}.npy"
        if not target.is_file():
            np.save(target, drive.read_scan(int(frame)).xyz)

    estimates, seconds, extra = {}, {}, {}
    # KISS-ICP's and KISS-SLAM's poses are kept (OUT/NAME/*_poses.npy, their seconds in results.json):
    # a run again, for dfgat's settings, does not pose the drive with them again
    earlier = (
        json.loads((out / "results.json").read_text())["methods"] if (out / "results.json").is_file() else {}
    )
    for method in ("kiss_icp", "kiss_slam"):
        kept = out / f"{method}_poses.npy"
        if method in earlier and kept.is_file() and not (method == "kiss_slam" and args.skip_kiss_slam):
            everything, seconds[method] = np.load(kept), earlier[method]["seconds"]
        elif method == "kiss_icp":
            started = time.perf_counter()
            everything = kiss_icp_odometry([drive.read_scan(i).xyz for i in range(len(drive))])
            seconds[method] = time.perf_counter() - started
            np.save(kept, everything)
        elif not args.skip_kiss_slam:
            started = time.perf_counter()
            everything = kiss_slam_poses(drive.velodyne_dir, kept)
            seconds[method] = time.perf_counter() - started
        else:
            continue
        estimates[method] = invert(everything[frames[0]]) @ everything[frames]
    for method, loops in (("dfgat", False), ("dfgat_loops", True)):
        reused = (out / method / "odometry" / "edges.jsonl").is_file() and method in earlier
        if loops:  # the loops searched afresh each run over the chain's edges (its seconds: the loops')
            shutil.rmtree(out / method, ignore_errors=True)
        elif reused:  # the chain imported afresh (the settings may have changed) from its edges' journal
            journal = (out / method / "odometry" / "edges.jsonl").read_bytes()
            shutil.rmtree(out / method)
            (out / method / "odometry").mkdir(parents=True)
            (out / method / "odometry" / "edges.jsonl").write_bytes(journal)
        started = time.perf_counter()
        estimates[method], summary = dfgat_poses(
            keyframes, out / method, loops, out / "dfgat" if loops else None
        )
        # the chain's edges come from its journal when it was registered before: its seconds are that run's
        seconds[method] = earlier[method]["seconds"] if reused else time.perf_counter() - started
        if loops:
            extra["loops"] = judge_loops(summary, truth, true_revisits(truth))

    # the two maps seen from above: the chain's, and the loops' with their edges drawn
    from dfgat.viz.birdseye import render_birds_eye

    for method, png in (("dfgat", "map_chain.png"), ("dfgat_loops", "map_loops.png")):
        links = (
            [tuple(p) for p in summary["registration"].get("loop_edges", [])]
            if method == "dfgat_loops"
            else []
        )
        render_birds_eye(out / method, 0, out / png, scans=120, metres_per_pixel=0.5, links=links)

    rows = {}
    for method, estimate in estimates.items():
        ate = aligned_ate(estimate, truth)
        rpe = relative_errors(estimate, truth)
        rows[method] = {
            "ate_m": ate,
            "ate_percent": 100.0 * ate / path,
            "rpe_cm": rpe[0],
            "rpe_deg": rpe[1],
            "seconds": seconds[method],
        }
    # acceptance 2 of issue 32: on a drive without revisits the loops change nothing
    extra["loops_moved_cm"] = 100.0 * float(
        np.linalg.norm(estimates["dfgat_loops"][:, :3, 3] - estimates["dfgat"][:, :3, 3], axis=1).max()
    )
    results = {"drive": out_name, "keyframes": len(frames), "path_m": path, "methods": rows, **extra}
    (out / "results.json").write_text(json.dumps(results, indent=2))
    print(
        f"\n{out_name}: {len(frames)} keyframes (every {args.keyframe_every}th of {len(drive)} scans), path {path:.0f} m"
    )
    print("| method | ATE (m) | ATE (% of path) | RPE (cm / deg) | s |\n|---|---:|---:|---|---:|")
    for method, row in rows.items():
        print(
            f"| {method} | {row['ate_m']:.2f} | {row['ate_percent']:.2f} | {row['rpe_cm']:.1f} / "
            f"{row['rpe_deg']:.2f} | {row['seconds']:.0f} |"
        )
    if "loops" in extra:
        loops = extra["loops"]
        print(
            f"loops: {loops.get('candidates', 0)} candidates, {loops.get('verified', 0)} verified, "
            f"{loops.get('kept', 0)} kept; true revisits {loops['true_revisits']}, recall "
            f"{loops['recall']:.1f} %, wrong kept {loops['wrong_kept']}; the loops moved the poses by at "
            f"most {extra['loops_moved_cm']:.1f} cm"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
