"""dfgat-register SRC REF: register two scans with DFGAT (shipped weights by default).

Prints the 4x4 transform mapping SRC into REF's frame, the fitness, the number of matches and the
time per stage. --out writes it as PREFIX.txt (4x4), PREFIX.npy and PREFIX.kitti.txt (one KITTI
12-value row; --out DIR/ writes DIR/transform.*); --gt adds RTE/RRE against a reference transform;
--png draws the aligned clouds from above with the matches (green correct, red wrong under --gt,
grey without). Existing files are kept unless --force, inputs are never written over, and all
outputs are checked before any work. Exit 0: registered; 2: bad input (one line `dfgat-register:
error: ...`, as every dfgat command); 3: a pose that cannot be trusted (too few voxels or inlier
correspondences: the reason is printed and no file is written; with --drive, a scan posed by such
an edge: the poses are written, summary.json says `trusted: false`).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

# fewer points than this cannot give 256 keypoints with their neighbourhoods
MIN_POINTS = 1000


def read_transform(path: str | Path) -> np.ndarray:
    """A 4x4 (or 3x4) text/.npy matrix, or one KITTI row of 12 values -> (4, 4)."""
    path = Path(path)
    try:
        values = np.load(path) if path.suffix == ".npy" else np.loadtxt(path, ndmin=2)
    except (OSError, ValueError) as error:
        raise ValueError(
            f"{path}: not a readable transform ({error}); expected a 4x4 matrix or 12 values"
        ) from error
    values = np.asarray(values, dtype=np.float64)
    if values.size == 12:
        values = values.reshape(3, 4)
    if values.shape == (3, 4):
        values = np.vstack([values, [0.0, 0.0, 0.0, 1.0]])
    if values.shape != (4, 4) or not np.isfinite(values).all():
        raise ValueError(
            f"{path}: holds {values.shape} values; expected a finite 4x4 matrix or a 12-value KITTI row"
        )
    rotation = values[:3, :3]
    if not np.allclose(rotation.T @ rotation, np.eye(3), atol=1e-4):
        raise ValueError(f"{path}: the 3x3 block is not a rotation (R^T R != I)")
    return values


# the name of the files --out DIR writes inside DIR
DEFAULT_OUT_NAME = "transform"


def transform_paths(prefix: str | Path) -> list[Path]:
    """--out PREFIX -> [PREFIX.txt (4x4), PREFIX.npy, PREFIX.kitti.txt]; a directory (existing, or
    written with a trailing slash) gets DIR/transform.*"""
    text = str(prefix)
    base = Path(prefix)
    if text.endswith(("/", "\\")) or base.is_dir():
        base = base / DEFAULT_OUT_NAME
    elif base.suffix in (".txt", ".npy"):
        base = base.with_suffix("")
    return [base.with_suffix(".txt"), base.with_suffix(".npy"), base.with_name(base.name + ".kitti.txt")]


def check_outputs(paths: Sequence[Path], inputs: Sequence[str | Path], force: bool) -> None:
    """Before any work: refuse to write onto an input, or over an existing file without --force."""
    sources = {Path(p).expanduser().resolve() for p in inputs if p}
    for path in paths:
        if path.expanduser().resolve() in sources:
            raise ValueError(f"{path}: is one of the inputs; choose another --out / --png")
        if path.exists() and not force:
            raise ValueError(f"{path}: exists; pass --force to overwrite it")
        if path.is_dir():
            raise ValueError(f"{path}: is a directory, expected a file name")


def write_transform(paths: Sequence[Path], transform: np.ndarray) -> list[Path]:
    """The transform as 4x4 text, .npy and one KITTI row, each written to a temporary file first and
    all renamed at the end: an interrupted or full-disk write leaves the earlier files as they were."""
    paths[0].parent.mkdir(parents=True, exist_ok=True)
    temporary = [p.with_name(f".{p.name}.tmp") for p in paths]
    try:
        np.savetxt(temporary[0], transform, fmt="%.9f")
        with open(temporary[1], "wb") as handle:
            np.save(handle, transform)
        np.savetxt(temporary[2], transform[:3, :4].reshape(1, 12), fmt="%.9e")
        for tmp in temporary:  # on disk before any rename
            with open(tmp, "rb") as handle:
                os.fsync(handle.fileno())
        for tmp, path in zip(temporary, paths):
            tmp.replace(path)
    except OSError as error:
        raise OSError(error.errno, f"could not write {paths[0].parent}/ ({error.strerror})") from error
    finally:
        for tmp in temporary:
            tmp.unlink(missing_ok=True)
    return list(paths)


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="dfgat-register",
        description="Register SRC to REF with DFGAT: prints the 4x4 transform mapping SRC into REF's frame.",
    )
    parser.add_argument(
        "src", nargs="?", help="source scan (.bin KITTI, .npy, .npz, .pcd, .ply, .xyz, .txt, ...)"
    )
    parser.add_argument("ref", nargs="?", help="reference scan (the frame the pose maps SRC into)")
    drive = parser.add_argument_group(
        "a whole drive (--drive SOURCE --out DIR): every scan posed, poses in KITTI and TUM formats, a map"
    )
    drive.add_argument(
        "--drive",
        default=None,
        help="a folder of scans, or a recording (ROS 1 bag, ROS 2 bag folder, .mcap, Ouster .pcap)",
    )
    drive.add_argument(
        "--topic", default=None, help="the recording's point-cloud topic (when it has several)"
    )
    drive.add_argument("--meta", default=None, help="an Ouster .pcap's metadata .json")
    drive.add_argument(
        "--odometry",
        choices=("registration", "auto", "kiss_icp"),
        default="registration",
        help="how the scans are posed (conf/odometry; default: registration)",
    )
    drive.add_argument(
        "--skip", type=int, default=None, help="edges to this many scans before each (default 2)"
    )
    drive.add_argument(
        "--no-loops",
        action="store_true",
        help="look for no loop closures (revisits registered into the pose graph; on by default)",
    )
    parser.add_argument(
        "--weights",
        default=None,
        help="a dfgat weights bundle: a path, or multisensor (default: the shipped default bundle)",
    )
    parser.add_argument("--icp", action="store_true", help="refine the pose with point-to-plane ICP")
    parser.add_argument(
        "--deterministic",
        action="store_true",
        help="with --icp: dfgat's own float64 ICP, the same pose bit for bit on every run and thread "
        "count; with --drive (registration odometry): the same poses bit for bit, clean or resumed",
    )
    parser.add_argument(
        "--fine-radius",
        type=float,
        default=2.0,
        help="patch radius (m) of the dense fine stage around matched keypoints; 0 turns it off",
    )
    parser.add_argument(
        "--candidates",
        choices=("matcher", "dense", "union"),
        default="union",
        help="where the pose's candidates come from: the matcher's rows, dense descriptor matches, "
        "or both (default: union)",
    )
    parser.add_argument(
        "--solver",
        choices=("ransac", "robin_gnc"),
        default="ransac",
        help="the robust solver over the candidates: dfgat's seeded RANSAC or KISS-Matcher's "
        "ROBIN + GNC-TLS (default: ransac)",
    )
    parser.add_argument(
        "--dense-samples",
        type=int,
        default=2000,
        help="points of each scan the dense candidates are taken among (default: 2000)",
    )
    parser.add_argument("--out", default=None, help="write PREFIX.txt, PREFIX.npy and PREFIX.kitti.txt")
    parser.add_argument("--gt", default=None, help="reference transform (4x4 or KITTI row) for RTE/RRE")
    parser.add_argument("--png", default=None, help="bird's-eye picture of the aligned scans and matches")
    parser.add_argument("--device", default="cpu", help="cpu, cuda, cuda:1, ...")
    parser.add_argument("--threads", type=int, default=None, help="CPU threads for torch")
    parser.add_argument("--force", action="store_true", help="overwrite existing --out / --png files")
    return parser.parse_args(argv)


def register_drive(args: argparse.Namespace) -> dict:
    """--drive SOURCE --out DIR: `dfgat.workflow.drive.register_whole_drive` with conf/odometry's
    settings, the command line's choices over them."""
    from dfgat.pipelines.describe import resolve_device
    from dfgat.workflow.drive import register_whole_drive
    from dfgat.workflow.stages import shipped_odometry

    if args.src or args.ref:
        raise ValueError("--drive registers a whole drive: give it no SRC REF scans")
    if not args.out:
        raise ValueError("--drive needs --out DIR: the folder for the poses, the map and the imported scans")
    unsupported = [flag for flag, value in (("--gt", args.gt), ("--png", args.png)) if value]
    if unsupported:
        raise ValueError(f"{', '.join(unsupported)}: for a pair of scans, not with --drive")
    if args.threads is not None and args.threads < 1:
        raise ValueError(f"--threads {args.threads}: expected a whole number >= 1")
    if args.skip is not None and args.skip < 1:
        raise ValueError(
            f"--skip {args.skip}: expected a whole number >= 1 (edges to that many scans before each)"
        )
    resolve_device(args.device)  # a missing CUDA is refused before the import writes anything
    if args.deterministic and args.odometry != "registration":
        raise ValueError(
            f"--deterministic with --odometry {args.odometry}: only registration odometry repeats bit for "
            "bit (KISS-ICP's threads do not); use --odometry registration"
        )
    odometry = shipped_odometry(args.odometry)
    odometry["registration"].update(weights=args.weights, device=args.device)
    if args.deterministic:
        odometry["registration"]["deterministic"] = True
    if args.skip is not None:
        odometry["registration"]["skip"] = args.skip
    if args.no_loops:
        odometry["registration"]["loops"]["enabled"] = False
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    summary = register_whole_drive(
        args.drive,
        args.out,
        odometry,
        topic=args.topic,
        meta=args.meta,
        force=args.force,
        progress=sys.stderr.isatty(),  # bars for a person watching, none in a log or a pipe
    )
    posed = summary.get("posed", {})
    print(
        f"{summary['scans']} scans posed ({summary['poses']}): "
        + ", ".join(f"{count} {how}" for how, count in posed.items() if count)
        + f"; path {summary.get('path_length_m', 0.0):.1f} m"
        + _loops_said(summary)
        + _rate_said(summary)
    )
    print("wrote " + ", ".join(summary["outputs"].values()))
    if not summary["trusted"]:
        predicted = (summary.get("registration") or {}).get("predicted", 0)
        how = f", {predicted} of them by the step before repeated (their own edge landed far from it)"
        print(
            f"dfgat-register: {posed.get('untrusted', 0)} of {summary['scans']} scans posed by an edge that "
            f"cannot be trusted (too few inliers){how if predicted else ''}; their poses are written, "
            "marked in summary.json",
            file=sys.stderr,
        )
    return {"registered": summary["trusted"], **summary}


def _rate_said(summary: dict) -> str:
    """'; posed in S s (R scans a second)': the import that posed the drive (a rerun that reuses it
    says the first run's time)."""
    seconds = summary.get("seconds")
    if not seconds:
        return ""
    return f"; posed in {seconds:.0f} s ({summary['scans'] / seconds:.2f} scans a second)"


def _loops_said(summary: dict) -> str:
    """'; loops: C candidates, V verified, K kept' when the drive's registration looked for any."""
    loops = (summary.get("registration") or {}).get("loops") or {}
    if not loops.get("candidates"):
        return ""
    return f"; loops: {loops['candidates']} candidates, {loops['verified']} verified, {loops['kept']} kept"


def register(args: argparse.Namespace) -> dict:
    import torch

    if args.drive:
        return register_drive(args)
    if not (args.src and args.ref):
        raise ValueError("give two scans (SRC REF), or a whole drive with --drive SOURCE --out DIR")
    if args.deterministic and not args.icp:
        raise ValueError("--deterministic is for the ICP refinement: give --icp too")

    from dfgat.data.io import read_points
    from dfgat.metrics.registration import SUCCESS_RRE_DEG, SUCCESS_RTE_M, pose_error
    from dfgat.pipelines.candidates import DenseSettings
    from dfgat.pipelines.describe import resolve_device
    from dfgat.pipelines.register import DFGATRegistration
    from dfgat.weights import load_weights

    device = resolve_device(args.device)  # before any work
    if args.fine_radius < 0:
        raise ValueError(f"--fine-radius {args.fine_radius}: expected a radius in metres >= 0 (0: off)")
    dense = DenseSettings(samples=args.dense_samples)  # refuses a bad sample size by name
    if args.threads is not None and args.threads < 1:
        raise ValueError(f"--threads {args.threads}: expected a whole number >= 1")
    out_paths = transform_paths(args.out) if args.out else []
    png_paths = [Path(args.png)] if args.png else []
    if png_paths and png_paths[0].suffix.lower() != ".png":
        raise ValueError(f"--png {args.png}: expected a file name ending in .png")
    check_outputs(out_paths + png_paths, (args.src, args.ref, args.gt, args.weights), args.force)
    if args.threads:
        torch.set_num_threads(args.threads)
    start = time.perf_counter()
    scans = []
    for path in (args.src, args.ref):
        # float64: map coordinates far from the origin stay exact until the pipeline centres them
        scans.append(read_points(path, min_points=MIN_POINTS, dtype=np.float64).xyz)
    read_s = time.perf_counter() - start
    transform_gt = read_transform(args.gt) if args.gt else None
    pipeline = DFGATRegistration(
        load_weights(args.weights, device=device),
        device=device,
        fine_radius=args.fine_radius,
        candidates=args.candidates,
        solver=args.solver,
        dense=dense,
    )
    result, matches = pipeline.register(scans[0], scans[1], refine=args.icp, deterministic=args.deterministic)
    reasons = pipeline.untrusted_reasons(result, scans[0], scans[1])
    timings = {"read": read_s, **result.timings}
    out = {
        "transform": result.transformation,
        "fitness": result.fitness,
        "matches": result.num_matches,
        "inliers": result.num_inliers,
        "candidates": result.num_candidates,
        "inlier_rmse": result.inlier_rmse,
        **({"icp_fitness": result.icp_fitness, "icp_rmse": result.icp_rmse} if args.icp else {}),
        "timings": timings,
        "registered": not reasons,
        "reasons": reasons,
    }

    np.set_printoptions(precision=6, suppress=True)
    print(f"transform (maps {args.src} into the frame of {args.ref}):")
    print(result.transformation)
    print(
        f"fitness {result.fitness:.3f}, inlier RMSE {result.inlier_rmse:.3f} m, "
        f"{len(matches.mutual)} mutual keypoint matches; the pose rests on {result.num_inliers} of "
        f"{result.num_candidates} {args.candidates} candidates ({args.solver})"
        + (f"; ICP: fitness {result.icp_fitness:.3f}, RMSE {result.icp_rmse:.3f} m" if args.icp else "")
    )
    print(
        "time: "
        + ", ".join(f"{k} {v:.3f} s" for k, v in timings.items())
        + f"; total {sum(timings.values()):.2f} s"
    )
    if transform_gt is not None:
        error = pose_error(result.transformation, transform_gt)
        out.update(rte_cm=error.rte_cm, rre_deg=error.rre_deg)
        print(
            f"against --gt: RTE {error.rte_cm:.1f} cm, RRE {error.rre_deg:.3f} deg, "
            f"{'success' if error.success else 'failure'} "
            f"(RTE < {SUCCESS_RTE_M:g} m and RRE < {SUCCESS_RRE_DEG:g} deg)"
        )
    if reasons:
        print("registered: false, the pose cannot be trusted: " + "; ".join(reasons), file=sys.stderr)
        print("(no files written)", file=sys.stderr)
        return out
    if out_paths:
        paths = write_transform(out_paths, result.transformation)
        print("wrote " + ", ".join(str(p) for p in paths))
    if args.png:
        from dfgat.viz.matches import draw_matches, match_correctness

        correct = None
        if transform_gt is not None:
            correct = match_correctness(
                matches.src_keypoints, matches.ref_keypoints, matches.mutual, transform_gt, radius=1.0
            )
        draw_matches(
            scans[0],
            scans[1],
            result.transformation,
            matches.src_keypoints,
            matches.ref_keypoints,
            matches.mutual,
            correct=correct,
            path=args.png,
        )
        print(f"wrote {args.png}")
    return out


# the exit status of a registration whose pose cannot be trusted (2 is a user error's, as everywhere)
UNTRUSTED_EXIT = 3


def main(argv: Sequence[str] | None = None) -> int:
    from dfgat.cli.common import one_line, user_error_types, user_wants_tracebacks

    args = parse_args(argv)
    try:
        out = register(args)
    except user_error_types() as error:  # the errors every dfgat command reports on one line
        if user_wants_tracebacks():
            raise
        print(f"dfgat-register: error: {one_line(error)}", file=sys.stderr)
        return 2
    return 0 if out["registered"] else UNTRUSTED_EXIT


if __name__ == "__main__":
    sys.exit(main())
