"""A soak of `dfgat-register --drive --deterministic` (issue 34, acceptance 4): RUNS runs on a 6-scan
drive, each into a fresh --out; every second one killed (SIGKILL) once its first edges are in the
journal and run again to the end. Each process's peak memory is read from the kernel (wait4's
ru_maxrss); the poses files of every run must be the same bytes, and the peak of the last runs must
not exceed the first runs' by more than 5 %.

    python bench/drive_soak.py             # 30 runs, about 20 minutes on 2 cores
    python bench/drive_soak.py --runs 6    # a shorter soak

Uses the synthetic_mini drive (sequence 00, every 4th scan) written to an MCAP file; nothing else is
read. Exit status 0 when the outputs are equal and the memory flat.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from dfgat.data.kitti import KittiOdometry
from dfgat.data.recording_export import export_drive

REPO = Path(__file__).resolve().parents[1]
OUTPUTS = ("poses_kitti.txt", "poses_tum.txt")


def synthetic_drive(scratch: Path) -> Path:
    """A 6-scan recording of synthetic_mini's first drive (synthesised here when missing)."""
    root = scratch / "synthetic"
    subprocess.run(
        [
            str(Path(sys.executable).parent / "dfgat-synth"),
            "data=synthetic_mini",
            f"data.root={root}",
            "data.sequences=[0]",
            "data.generator.frames_per_sequence=24",
            "birds_eye_png=false",
            f"hydra.run.dir={scratch / 'synth_run'}",
        ],
        check=True,
        capture_output=True,
    )
    drive = KittiOdometry(root)[0]
    return Path(export_drive(drive.directory, scratch / "drive.mcap", "mcap", every=4)["path"])


def run_drive(recording: Path, out: Path, kill_after_edges: int | None = None) -> tuple[int, int]:
    """One `--drive` run into `out` -> (its exit status, its peak resident memory in KiB); killed
    once `kill_after_edges` edges are journalled when given (status -9)."""
    command = [
        str(Path(sys.executable).parent / "dfgat-register"),
        "--drive",
        str(recording),
        "--out",
        str(out),
        "--deterministic",
        "--threads",
        "1",
    ]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    journal = out / "kitti" / "odometry" / "edges.jsonl"
    while kill_after_edges is not None and process.poll() is None:
        if journal.is_file() and len(journal.read_bytes().splitlines()) >= kill_after_edges:
            process.send_signal(signal.SIGKILL)
            break
        time.sleep(0.05)
    _, status, usage = os.wait4(process.pid, 0)
    return os.waitstatus_to_exitcode(status), usage.ru_maxrss


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=30)
    args = parser.parse_args()
    scratch = Path(tempfile.mkdtemp(prefix="dfgat-soak-"))
    recording = synthetic_drive(scratch)
    peaks, outputs, killed = [], set(), 0
    for k in range(args.runs):
        out = scratch / f"run_{k:02d}"
        if k % 2 == 1:
            status, peak = run_drive(recording, out, kill_after_edges=2)
            killed += status == -signal.SIGKILL
        status, peak = run_drive(recording, out)
        if status != 0:
            print(f"run {k}: exit status {status}")
            return 1
        peaks.append(peak)
        outputs.add(tuple((out / name).read_bytes() for name in OUTPUTS))
        print(
            f"run {k:2d}{' (killed, resumed)' if k % 2 else '':<18} peak {peak / 1024:7.1f} MiB", flush=True
        )
    first, last = max(peaks[:3]), max(peaks[-3:])
    flat = last <= 1.05 * first
    print(
        f"{args.runs} runs ({killed} killed and resumed): {len(outputs)} distinct poses output(s); "
        f"peak memory first 3 runs {first / 1024:.1f} MiB, last 3 {last / 1024:.1f} MiB "
        f"({'flat' if flat else 'GROWING'})"
    )
    return 0 if len(outputs) == 1 and flat else 1


if __name__ == "__main__":
    sys.exit(main())
