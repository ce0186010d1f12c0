"""Registration speed: DFGAT end to end against Open3D FPFH + RANSAC on the same pairs, side by side
(dfgat-eval's dfgat and fpfh_ransac rows, through its runner `dfgat.eval.runner`).

    python bench/registration_speed.py                 # 10 synthetic standard test pairs, this CPU
    python bench/registration_speed.py --pairs 30 --threads 2
    python bench/registration_speed.py --device cuda   # the networks on a GPU (FPFH stays on the CPU)

Prints per-pair latency by stage (read, voxelise, backbone, keypoints, GAT, Sinkhorn, pose) for
DFGAT and (voxelise + normals + FPFH, RANSAC) for the baseline, their success rates on the same
pairs and the ratio; then the matcher's cost as the keypoint count K grows and the backbone's as the
voxel shrinks, with peak memory. Both methods get the same CPU threads (torch and Open3D's OpenMP).
Needs the synthetic dataset and its pair lists (`dfgat-synth`, `dfgat-pairs`).
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--pairs", type=int, default=10, help="the first N pairs of the split")
    parser.add_argument("--data", default=str(REPO / "data" / "synthetic"))
    parser.add_argument("--pairs-dir", default=str(REPO / "data" / "pairs" / "synthetic" / "standard"))
    parser.add_argument("--split", default="test")
    parser.add_argument("--weights", default=None, help="a weights bundle (default: the shipped one)")
    parser.add_argument("--threads", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--keypoints", default="128,256,512,1024,2048")
    parser.add_argument("--voxels", default="0.6,0.45,0.3,0.2")
    parser.add_argument("--repeats", type=int, default=3, help="timed runs per scaling point (median)")
    return parser.parse_args()


def peak_rss_mib() -> float:
    """The process's peak resident memory so far (Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def synchronise(device) -> None:
    import torch

    if device.type == "cuda":
        torch.cuda.synchronize(device)


def median_time(function, device, repeats: int) -> float:
    function()  # warm-up (allocator, kernels, caches)
    times = []
    for _ in range(repeats):
        synchronise(device)
        start = time.perf_counter()
        function()
        synchronise(device)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def random_cloud(count: int, descriptor_dim: int, global_dim: int, generator, device) -> dict:
    """A padded batch of one cloud of `count` random keypoints with every array an encoder reads."""
    import torch

    descriptors = torch.randn(1, count, descriptor_dim, generator=generator)
    cloud = {
        "xyz": torch.randn(1, count, 3, generator=generator) * 20,
        "scores": torch.rand(1, count, generator=generator),
        "descriptors": torch.nn.functional.normalize(descriptors, dim=-1),
        "fpfh": torch.rand(1, count, 33, generator=generator),
        "patches": torch.randn(1, count, 32, 3, generator=generator),
        "global_feature": torch.randn(1, global_dim, generator=generator),
        "mask": torch.ones(1, count, dtype=torch.bool),
    }
    return {key: value.to(device) for key, value in cloud.items()}


def table(title: str, header: list[str], rows: list[list[str]]) -> None:
    from rich import print as rich_print
    from rich.table import Table

    out = Table(title=title)
    for i, name in enumerate(header):
        out.add_column(name, justify="left" if i == 0 else "right")
    for row in rows:
        out.add_row(*row)
    rich_print(out)


def main() -> int:
    args = parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", str(args.threads))
    import numpy as np
    import open3d as o3d
    import torch

    from dfgat.data.kitti import KittiOdometry
    from dfgat.data.pairs import pair_list_path, read_pair_list
    from dfgat.eval.benchmark import RegistrationBenchmark
    from dfgat.eval.pairs import BenchmarkPairs
    from dfgat.geometry.registration import voxel_downsample
    from dfgat.models.backbone import KPConvBackbone
    from dfgat.pipelines.register import DFGATRegistration
    from dfgat.weights import load_weights

    torch.set_num_threads(args.threads)
    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    device = torch.device(args.device)
    pair_list = pair_list_path(args.pairs_dir, args.split)
    if not pair_list.is_file() or not Path(args.data).is_dir():
        print(
            f"needs the synthetic dataset at {args.data} and its pair list {pair_list}: run `dfgat-synth` "
            "and `dfgat-pairs` first (about 7 minutes on 2 cores), or pass --data and --pairs-dir",
            file=sys.stderr,
        )
        return 2
    pairs = read_pair_list(pair_list)[: args.pairs]
    dataset = KittiOdometry(args.data)
    weights = load_weights(args.weights, device=device)
    pipeline = DFGATRegistration(weights, device=device)
    name = torch.cuda.get_device_name(device) if device.type == "cuda" else f"CPU, {args.threads} threads"
    print(f"device: {name}; {len(pairs)} pairs of {pair_list}; weights {weights.path}")

    # ---- end to end, the same pairs for both methods (dfgat-eval's rows, its default settings)
    benchmark = RegistrationBenchmark(["fpfh_ransac", "dfgat"], dfgat=pipeline)
    dfgat_stages: list[dict[str, float]] = []
    fpfh_stages: list[dict[str, float]] = []
    dfgat_ok, fpfh_ok = [], []
    first = None
    scan_pairs = BenchmarkPairs(dataset, pairs)
    for index, pair in enumerate(pairs):
        start = time.perf_counter()
        scans = scan_pairs.read(pair)
        read_s = time.perf_counter() - start
        if first is None:
            first = (scans.src, scans.ref)
            pipeline.register(scans.src, scans.ref)  # warm-up, not counted
        synchronise(device)
        fpfh, dfgat = benchmark.evaluate_pair(scans.src, scans.ref, scans.transform, *scans.ids)
        synchronise(device)
        dfgat_stages.append({"read": read_s, **dfgat.timings})
        dfgat_ok.append(dfgat.success)
        fpfh_stages.append(
            {"read": read_s, "voxelise+normals+fpfh": fpfh.timings["fpfh"], "ransac": fpfh.timings["ransac"]}
        )
        fpfh_ok.append(fpfh.success)
        print(
            f"pair {index + 1}/{len(pairs)}: DFGAT {sum(dfgat_stages[-1].values()):.2f} s "
            f"({'ok' if dfgat_ok[-1] else 'fail'}), FPFH + RANSAC {sum(fpfh_stages[-1].values()):.2f} s "
            f"({'ok' if fpfh_ok[-1] else 'fail'})",
            flush=True,
        )
    end_to_end_peak = peak_rss_mib()

    def mean_stage(stages: list[dict[str, float]], key: str) -> float:
        return float(np.mean([s.get(key, 0.0) for s in stages]))

    dfgat_total = float(np.mean([sum(s.values()) for s in dfgat_stages]))
    fpfh_total = float(np.mean([sum(s.values()) for s in fpfh_stages]))
    rows = [[f"DFGAT: {key}", f"{1000 * mean_stage(dfgat_stages, key):.1f}"] for key in dfgat_stages[0]]
    rows += [["DFGAT: total", f"{1000 * dfgat_total:.1f}"]]
    rows += [
        [f"FPFH + RANSAC: {key}", f"{1000 * mean_stage(fpfh_stages, key):.1f}"] for key in fpfh_stages[0]
    ]
    rows += [["FPFH + RANSAC: total", f"{1000 * fpfh_total:.1f}"]]
    table(
        "Per-pair latency (ms, mean over the pairs; DFGAT's describing stages cover both scans)",
        ["stage", "ms"],
        rows,
    )
    table(
        "Side by side",
        ["method", "s per pair", "success (%)", "speed-up vs FPFH + RANSAC"],
        [
            ["FPFH + RANSAC", f"{fpfh_total:.3f}", f"{100 * np.mean(fpfh_ok):.1f}", "1.00x"],
            [
                "DFGAT",
                f"{dfgat_total:.3f}",
                f"{100 * np.mean(dfgat_ok):.1f}",
                f"{fpfh_total / dfgat_total:.2f}x",
            ],
        ],
    )
    print(
        f"RATIO fpfh_ransac_s / dfgat_s = {fpfh_total / dfgat_total:.2f} (target >= 2); "
        f"success DFGAT {100 * np.mean(dfgat_ok):.1f} % vs FPFH + RANSAC {100 * np.mean(fpfh_ok):.1f} %; "
        f"peak RSS {end_to_end_peak:.0f} MiB"
    )

    # ---- the matcher as K grows: random clouds of K keypoints with the cached arrays' widths
    matcher = pipeline.matcher
    descriptor_dim = weights.backbone.descriptor_dim
    rows = []
    for count in [int(k) for k in args.keypoints.split(",")]:
        generator = torch.Generator().manual_seed(count)
        q = random_cloud(count, descriptor_dim, weights.backbone.global_dim, generator, device)
        s = random_cloud(count, descriptor_dim, weights.backbone.global_dim, generator, device)
        if device.type == "cuda":
            torch.cuda.reset_peak_memory_stats(device)
        with torch.no_grad():
            seconds = median_time(lambda q=q, s=s: matcher(q, s), device, args.repeats)
        memory = (
            f"{torch.cuda.max_memory_allocated(device) / 2**20:.0f} MiB (GPU)"
            if device.type == "cuda"
            else f"{peak_rss_mib():.0f} MiB (process RSS)"
        )
        rows.append([str(count), f"{1000 * seconds:.1f}", memory])
    table("Matcher (encoder + graph attention + Sinkhorn) as K grows", ["K", "ms", "peak memory"], rows)

    # ---- the backbone as the voxel shrinks: the shipped weights with another first voxel
    src = first[0]
    rows = []
    for voxel in [float(v) for v in args.voxels.split(",")]:
        backbone = KPConvBackbone(**{**weights.backbone.config, "first_voxel_size": voxel})
        backbone.load_state_dict(weights.backbone.state_dict())
        backbone = backbone.to(device).eval()
        points = voxel_downsample(src, voxel)

        def run(backbone=backbone, points=points):
            features, pyramid = backbone.prepare_batch(points, [len(points)])
            with torch.no_grad():
                backbone(features.to(device), [level.to(device) for level in pyramid])

        if device.type == "cuda":
            torch.cuda.reset_peak_memory_stats(device)
        seconds = median_time(run, device, args.repeats)
        memory = (
            f"{torch.cuda.max_memory_allocated(device) / 2**20:.0f} MiB (GPU)"
            if device.type == "cuda"
            else f"{peak_rss_mib():.0f} MiB (process RSS)"
        )
        rows.append([f"{voxel:.2f}", str(len(points)), f"{1000 * seconds:.1f}", memory])
    table(
        "Backbone (pyramid + forward) on one scan as the voxel shrinks",
        ["voxel (m)", "points", "ms", "peak memory"],
        rows,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
