"""`dfgat-register --icp --deterministic` on five real pairs (the shared HDL-64E scans 1 -> 0 and the
first pair of every shared dev drive): twice with --threads 1, twice with --threads 2, each a fresh
process. A pair holds when all four transform.npy files are the same bytes.

    python bench/deterministic_pairs.py          # about 2 minutes on 2 cores
    PER_DRIVE=3 python bench/deterministic_pairs.py     # the first 3 pairs of every dev drive
    FLAGS="--icp" python bench/deterministic_pairs.py   # the same without --deterministic

Exit status 0 when every pair holds. Pairs whose scans are absent (../shared not beside the
repository) are skipped and said so.
"""

from __future__ import annotations

import json
import os
import shlex
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "real"


def real_pairs(per_drive: int = 1) -> list[tuple[str, Path, Path]]:
    """(name, source scan, reference scan) of the pairs: the HDL-64E one and the first `per_drive` of
    every dev drive (a pair file's row maps j into i)."""
    found = [
        (
            "hdl64 1->0",
            SHARED / "hdl64" / "velodyne" / "000001.bin",
            SHARED / "hdl64" / "velodyne" / "000000.bin",
        )
    ]
    for drive in sorted((SHARED / "dev").glob("*/pairs.jsonl")):
        scans = drive.parent / "velodyne"
        for line in drive.read_text().splitlines()[:per_drive]:
            row = json.loads(line)
            name = f"{drive.parent.name} {row['j']}->{row['i']}"
            found.append((name, scans / f"{row['j']:06d}.bin", scans / f"{row['i']:06d}.bin"))
    return found


def register(source: Path, reference: Path, threads: int, out: Path, flags: list[str]) -> np.ndarray | None:
    """The pose one fresh process writes, or None when it cannot be trusted (exit status 3: no file)."""
    env = {**os.environ, "OMP_NUM_THREADS": str(threads)}
    command = [
        str(Path(sys.executable).parent / "dfgat-register"),
        str(source),
        str(reference),
        *flags,
        "--threads",
        str(threads),
        "--out",
        f"{out}/",
    ]
    done = subprocess.run(command, capture_output=True, text=True, env=env, timeout=600)
    if done.returncode not in (0, 3):
        raise SystemExit(f"{shlex.join(command)} failed:\n{done.stderr[-1500:]}")
    return np.load(out / "transform.npy") if done.returncode == 0 else None


def main() -> int:
    flags = shlex.split(os.environ.get("FLAGS", "--icp --deterministic"))
    scratch = Path(tempfile.mkdtemp(prefix="dfgat-determinism-"))
    held = tried = 0
    print(f"flags: {' '.join(flags)}")
    for name, source, reference in real_pairs(int(os.environ.get("PER_DRIVE", "1"))):
        if not (source.is_file() and reference.is_file()):
            print(f"{name:<28} skipped ({source} or {reference} absent)")
            continue
        tried += 1
        runs = {
            (threads, k): register(source, reference, threads, scratch / f"{tried}_{threads}_{k}", flags)
            for threads in (1, 2)
            for k in (1, 2)
        }
        if any(pose is None for pose in runs.values()):
            trusted = sum(pose is not None for pose in runs.values())
            print(f"{name:<28} untrusted in {4 - trusted} of 4 runs (no pose written): not counted")
            tried -= 1
            continue
        distinct = len({pose.tobytes() for pose in runs.values()})
        across = float(np.abs(runs[(1, 1)] - runs[(2, 1)]).max())
        held += distinct == 1
        verdict = "bit-identical" if distinct == 1 else f"{distinct} distinct poses"
        print(f"{name:<28} {verdict:<20} max |T(1 thread) - T(2 threads)| = {across:.3g}")
    print(f"{held} of {tried} pairs bit-identical across --threads 1/2 and repeats")
    return 0 if held == tried and tried else 1


if __name__ == "__main__":
    sys.exit(main())
