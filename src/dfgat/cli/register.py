"""dfgat-register SRC TGT: register two scans with DFGAT (shipped weights by default).

Prints the 4x4 transform mapping SRC into TGT's frame, the fitness, the number of matches and the
time per stage. --out writes it as PREFIX.txt (4x4), PREFIX.npy and PREFIX.kitti.txt (one KITTI
12-value row); --gt adds RTE/RRE against a reference transform; --png draws the aligned clouds from
above with the matches (green correct, red wrong under --gt, grey without).
"""

from __future__ import annotations

import argparse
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


def write_transform(prefix: str | Path, transform: np.ndarray) -> list[Path]:
    """-> PREFIX.txt (4x4), PREFIX.npy, PREFIX.kitti.txt (the top 3x4 as one row)."""
    prefix = Path(prefix)
    base = prefix.with_suffix("") if prefix.suffix in (".txt", ".npy") else prefix
    base.parent.mkdir(parents=True, exist_ok=True)
    paths = [base.with_suffix(".txt"), base.with_suffix(".npy"), base.with_name(base.name + ".kitti.txt")]
    np.savetxt(paths[0], transform, fmt="%.9f")
    np.save(paths[1], transform)
    np.savetxt(paths[2], transform[:3, :4].reshape(1, 12), fmt="%.9e")
    return paths


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="dfgat-register",
        description="Register SRC to TGT with DFGAT: prints the 4x4 transform mapping SRC into TGT's frame.",
    )
    parser.add_argument("src", help="source scan (.bin KITTI, .npy, .npz, .pcd, .ply, .xyz, .txt, ...)")
    parser.add_argument("tgt", help="target (reference) scan")
    parser.add_argument(
        "--weights", default=None, help="a dfgat weights bundle (default: the shipped weights)"
    )
    parser.add_argument("--icp", action="store_true", help="refine the pose with point-to-plane ICP")
    parser.add_argument(
        "--fine-radius",
        type=float,
        default=2.0,
        help="patch radius (m) of the dense fine stage around matched keypoints; 0 turns it off",
    )
    parser.add_argument("--out", default=None, help="write PREFIX.txt, PREFIX.npy and PREFIX.kitti.txt")
    parser.add_argument("--gt", default=None, help="reference transform (4x4 or KITTI row) for RTE/RRE")
    parser.add_argument("--png", default=None, help="bird's-eye picture of the aligned scans and matches")
    parser.add_argument("--device", default="cpu", help="cpu, cuda, cuda:1, ...")
    parser.add_argument("--threads", type=int, default=None, help="CPU threads for torch")
    return parser.parse_args(argv)


def register(args: argparse.Namespace) -> dict:
    import torch

    from dfgat.data.io import read_points
    from dfgat.metrics.registration import SUCCESS_RRE_DEG, SUCCESS_RTE_M, pose_error
    from dfgat.pipelines.register import DFGATRegistration, resolve_device
    from dfgat.weights import load_weights

    device = resolve_device(args.device)  # before any work
    if args.fine_radius < 0:
        raise ValueError(f"--fine-radius {args.fine_radius}: expected a radius in metres >= 0 (0: off)")
    if args.threads:
        torch.set_num_threads(args.threads)
    start = time.perf_counter()
    scans = []
    for path in (args.src, args.tgt):
        cloud = read_points(path, min_points=MIN_POINTS)
        scans.append(cloud.xyz.astype(np.float32))
    read_s = time.perf_counter() - start
    transform_gt = read_transform(args.gt) if args.gt else None
    pipeline = DFGATRegistration(
        load_weights(args.weights, device=device), device=device, fine_radius=args.fine_radius
    )
    result, matches = pipeline.register(scans[0], scans[1], refine=args.icp)
    timings = {"read": read_s, **result.timings}
    out = {
        "transform": result.transformation,
        "fitness": result.fitness,
        "matches": result.num_matches,
        "inlier_rmse": result.inlier_rmse,
        "timings": timings,
    }

    np.set_printoptions(precision=6, suppress=True)
    print(f"transform (maps {args.src} into the frame of {args.tgt}):")
    print(result.transformation)
    print(
        f"fitness {result.fitness:.3f}, inlier RMSE {result.inlier_rmse:.3f} m, "
        f"{result.num_matches} mutual matches ({len(matches.candidates)} used by RANSAC)"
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
    if args.out:
        paths = write_transform(args.out, result.transformation)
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


def main(argv: Sequence[str] | None = None) -> int:
    from dfgat.checkpoints import CheckpointError
    from dfgat.data.io import PointCloudError

    args = parse_args(argv)
    try:
        register(args)
    except (PointCloudError, CheckpointError, ValueError, FileNotFoundError) as error:
        print(f"dfgat-register: {error}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
