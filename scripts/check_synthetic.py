"""Check that a generated dataset's scans and poses agree, read back through the KITTI reader.

    python scripts/check_synthetic.py data/synthetic [--pairs 20]

Point-to-plane ICP (0.1 m voxels) on random consecutive pairs, started from the written ground truth
T_ij = inv(W_i) W_j; prints how far ICP moves it (median and worst) and the points per scan.
"""

from __future__ import annotations

import argparse

import numpy as np

from dfgat.data.kitti import KittiOdometry
from dfgat.geometry.registration import icp
from dfgat.metrics.registration import transform_errors


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("root")
    parser.add_argument("--pairs", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    dataset = KittiOdometry(args.root)
    sequences = dataset.available_sequences()
    rng = np.random.default_rng(args.seed)
    movements, counts = [], []
    for _ in range(args.pairs):
        sequence = dataset[int(rng.choice(sequences))]
        i = int(rng.integers(0, len(sequence) - 1))
        target, source = sequence.read_scan(i).xyz, sequence.read_scan(i + 1).xyz
        truth = sequence.relative_transform(i, i + 1)
        result = icp(
            source,
            target,
            init=truth,
            max_correspondence_distance=0.4,
            max_iteration=50,
            voxel_size=0.1,
            method="point_to_plane",
        )
        movements.append(transform_errors(result.transformation, truth))
        counts += [len(source), len(target)]
    movements = np.array(movements)
    median_cm, median_deg = np.median(movements[:, 0]) * 100, np.median(movements[:, 1])
    print(
        f"{args.pairs} consecutive pairs: ICP moved the ground truth by a median {median_cm:.3f} cm and "
        f"{median_deg:.4f} deg (worst {movements[:, 0].max() * 100:.3f} cm, {movements[:, 1].max():.4f} deg)"
    )
    print(f"points per scan: min {min(counts)}, median {int(np.median(counts))}, max {max(counts)}")


if __name__ == "__main__":
    main()
