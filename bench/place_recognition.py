"""Place recognition on a drive that comes back (issue 32): which earlier keyframe each keyframe is
recognised as, by the backbone's pooled global descriptor and by MapClosures (the detector of
KISS-SLAM), against the true revisits.

    python bench/place_recognition.py --route out_and_back --frames 1200 --seed 1 --feature-poor \
        --range-noise 0.1 --keyframe-every 16

The drive is bench/loop_drive.py's of the same arguments (data/loop_drives/NAME, synthesised here when
it is not there yet); the keyframes are its every --keyframe-every-th scan, as loop_drive poses them.

  truth        a keyframe revisits when an earlier keyframe lies within `--radius` metres of it (true
               positions) and the drive travelled at least `--min-travel` metres in between (10 m
               as the loop candidate rule, conf/odometry/auto.yaml; 50 m back, where the rule's is 40)
  global       the shipped backbone's global feature (max-pooled over its coarsest level) of every
               keyframe; the earlier keyframe at least `--min-travel` back with the highest cosine
               similarity is the keyframe's guess
  mapclosures  MapClosures' best closure of each keyframe's local map (the scans within
               `--local-map` metres of travel around it, merged by the true poses: local odometry
               drifts by centimetres over that, so the poses do not decide the outcome), queried
               in drive order as KISS-SLAM does; run by the interpreter of .venv-kiss-slam (it pins an
               older numpy than dfgat's; bench/loop_drive.py makes it), its own runner below
A guess is right when it lies within `--radius` metres of the keyframe by the true poses. Printed:
recall@1 over the revisiting keyframes (the global descriptor always guesses; MapClosures guesses
only with more than its inlier threshold), and the guesses made where no revisit exists or that are
wrong (what a verifier must refuse). OUT/place_recognition.json keeps the figures.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SLAM_PYTHON = REPO / ".venv-kiss-slam" / "bin" / "python"


def eligible(distance: np.ndarray, query: int, min_travel: float) -> np.ndarray:
    """Earlier keyframes the drive left at least `min_travel` metres before reaching `query`."""
    return np.flatnonzero(distance[query] - distance[:query] >= min_travel)


def true_revisits(
    positions: np.ndarray, distance: np.ndarray, radius: float, min_travel: float
) -> dict[int, set[int]]:
    """{keyframe: the earlier keyframes within `radius` of it, `min_travel` or more back}; positions
    (K, 3), distance (K,) the metres travelled to each."""
    revisits = {}
    for query in range(len(positions)):
        earlier = eligible(distance, query, min_travel)
        near = earlier[np.linalg.norm(positions[earlier] - positions[query], axis=1) <= radius]
        if len(near):
            revisits[query] = set(near.tolist())
    return revisits


def global_guesses(scans: list[np.ndarray], distance: np.ndarray, min_travel: float) -> dict[int, int]:
    """{keyframe: the eligible earlier keyframe of most similar pooled backbone descriptor}."""
    import torch

    from dfgat.geometry.registration import voxel_downsample
    from dfgat.pipelines.describe import describe_voxels
    from dfgat.weights import load_weights

    backbone = load_weights().backbone
    torch.set_num_threads(2)
    features = []
    for xyz in scans:
        points = voxel_downsample(xyz, backbone.first_voxel_size)
        feature = describe_voxels(backbone, points)["global_feature"]
        features.append(feature / max(np.linalg.norm(feature), 1e-12))
    features = np.stack(features)
    guesses = {}
    for query in range(len(scans)):
        earlier = eligible(distance, query, min_travel)
        if len(earlier):
            guesses[query] = int(earlier[np.argmax(features[earlier] @ features[query])])
    return guesses


def local_maps(drive, frames: np.ndarray, poses: np.ndarray, half_length: float) -> list[np.ndarray]:
    """Each keyframe's local map: the drive's scans within `half_length` metres of travel of it,
    merged by the true poses into the keyframe's frame."""
    from dfgat.geometry.se3 import invert
    from dfgat.pipelines.loops import travelled

    distance = travelled(poses)
    maps = []
    for frame in frames:
        near = np.flatnonzero(np.abs(distance - distance[frame]) <= half_length)
        into = invert(poses[frame])
        parts = []
        for index in near[:: max(1, len(near) // 20)]:  # at most about 20 scans a map
            relative = into @ poses[index]
            xyz = drive.read_scan(int(index)).xyz
            parts.append(xyz @ relative[:3, :3].T + relative[:3, 3])
        maps.append(np.concatenate(parts).astype(np.float64))
    return maps


def mapclosures_closures(maps: list[np.ndarray]) -> list[tuple[int, int, int]]:
    """Every closure MapClosures reports, (keyframe, earlier keyframe, inliers), from .venv-kiss-slam."""
    if not SLAM_PYTHON.is_file():
        raise SystemExit(f"{SLAM_PYTHON}: missing; `python bench/loop_drive.py` makes it (pip kiss-slam)")
    with tempfile.TemporaryDirectory() as folder:
        archive = Path(folder) / "maps.npz"
        np.savez(archive, *maps)
        out = Path(folder) / "closures.json"
        subprocess.run([str(SLAM_PYTHON), __file__, "--runner", str(archive), str(out)], check=True)
        return [
            (int(query), int(target), int(inliers)) for query, target, inliers in json.loads(out.read_text())
        ]


def run_mapclosures(archive: str, out: str) -> None:
    """The runner (in .venv-kiss-slam, importing nothing of dfgat): every local map in order, each
    closure MapClosures finds from it to the maps before it (consecutive maps overlap, so the best
    one alone would mostly be the map before)."""
    from map_closures.map_closures import MapClosures

    detector = MapClosures()
    with np.load(archive) as stored:
        maps = [stored[f"arr_{index}"] for index in range(len(stored.files))]
    found = []
    for index, local_map in enumerate(maps):
        for closure in detector.get_closures(index, local_map):
            target = closure.target_id if closure.source_id == index else closure.source_id
            found.append([index, int(target), int(closure.number_of_inliers)])
    Path(out).write_text(json.dumps(found))


def judge(
    guesses: dict[int, int], revisits: dict[int, set[int]], positions: np.ndarray, radius: float
) -> dict[str, float]:
    """Recall@1 over the revisiting keyframes; wrong guesses (farther than `radius`), where a
    revisit exists and where none does."""

    def right(query: int, target: int) -> bool:
        return float(np.linalg.norm(positions[query] - positions[target])) <= radius

    hits = sum(query in guesses and right(query, guesses[query]) for query in revisits)
    wrong = [query for query, target in guesses.items() if not right(query, target)]
    return {
        "revisiting": len(revisits),
        "recalled": hits,
        "recall_at_1": 100.0 * hits / len(revisits) if revisits else float("nan"),
        "guesses": len(guesses),
        "wrong": len(wrong),
        "wrong_where_no_revisit": sum(query not in revisits for query in wrong),
    }


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sys.path.insert(0, str(Path(__file__).parent))
    import loop_drive

    parser.add_argument("--route", default="out_and_back", choices=("random", "out_and_back", "circuit"))
    parser.add_argument("--sensor", default="vlp16")
    parser.add_argument("--frames", type=int, default=1200)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--keyframe-every", type=int, default=5)
    parser.add_argument("--feature-poor", action="store_true")
    parser.add_argument("--range-noise", type=float)
    parser.add_argument("--radius", type=float, default=10.0)
    parser.add_argument("--min-travel", type=float, default=50.0)
    # KISS-SLAM closes a local map every 100 m of travel (its splitting_distance)
    parser.add_argument("--local-map", type=float, default=50.0, help="half length (m of travel)")
    parser.add_argument("--inliers", type=int, default=5, help="MapClosures' own threshold (its default)")
    parser.add_argument("--out", type=Path, default=REPO / "logs" / "loops")
    args = parser.parse_args()
    from dfgat.data.kitti import KittiOdometry
    from dfgat.geometry.se3 import invert
    from dfgat.pipelines.loops import travelled

    wanted = loop_drive.LoopDrive.from_args(args)
    name, root = wanted.name, wanted.root
    if not (root / "sequences").is_dir():
        loop_drive.synthesise(wanted)
    drive = KittiOdometry(root)[0]
    poses = invert(drive.lidar_poses[0]) @ drive.lidar_poses
    frames = np.arange(0, len(drive), args.keyframe_every)
    positions, distance = poses[frames, :3, 3], travelled(poses[frames])
    revisits = true_revisits(positions, distance, args.radius, args.min_travel)
    scans = [drive.read_scan(int(frame)).xyz for frame in frames]

    figures = {
        "global": judge(global_guesses(scans, distance, args.min_travel), revisits, positions, args.radius)
    }
    best: dict[int, tuple[int, int]] = {}  # keyframe: (inliers, earlier keyframe), eligible ones only
    for query, target, inliers in mapclosures_closures(local_maps(drive, frames, poses, args.local_map)):
        if inliers > args.inliers and distance[query] - distance[target] >= args.min_travel:
            best[query] = max(best.get(query, (0, -1)), (inliers, target))
    figures["mapclosures"] = judge(
        {query: target for query, (_, target) in best.items()}, revisits, positions, args.radius
    )
    out = args.out / f"{name}_kf{args.keyframe_every}"
    out.mkdir(parents=True, exist_ok=True)
    (out / "place_recognition.json").write_text(
        json.dumps({"settings": vars(args) | {"out": str(args.out)}, **figures}, indent=2)
    )
    print(
        f"{name}, every {args.keyframe_every}th scan: {len(frames)} keyframes, {len(revisits)} revisit a place "
        f"within {args.radius:g} m, {args.min_travel:g} m or more back"
    )
    print(
        "| place recognition | recall@1 | guesses | wrong | wrong where no revisit |\n|---|---:|---:|---:|---:|"
    )
    for method, row in figures.items():
        print(
            f"| {method} | {row['recall_at_1']:.1f} % ({row['recalled']} of {row['revisiting']}) | "
            f"{row['guesses']} | {row['wrong']} | {row['wrong_where_no_revisit']} |"
        )
    return 0


if __name__ == "__main__":
    if sys.argv[1:2] == ["--runner"]:
        run_mapclosures(*sys.argv[2:4])
    else:
        sys.exit(main())
