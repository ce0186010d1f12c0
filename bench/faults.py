"""Fault injection: kill dfgat's long jobs (synth, pairs, extract, eval) at random points, run two writers at once, fill a small disk,
and check that every run resumes or is refused and that no file ends up corrupted.

    python bench/faults.py                  # about 5-10 minutes on 2 cores
    python bench/faults.py --kills 3 --seed 1

Each stage first makes a clean reference in its own folder, then for every kill: starts the command,
SIGKILLs it after a random delay, runs it again to completion, and compares every output file with the
reference (bytes; pair lists and per-pair CSVs by content). Prints, per stage and in total: runs tried,
resumed (the rerun finished what the killed run left), refused (a concurrent or full-disk run that
stopped with a message), and corrupted files (must be 0).
"""

from __future__ import annotations

import argparse
import csv
import filecmp
import functools
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

BIN = Path(sys.executable).parent
MINI = ["data=synthetic_mini", "data.sequences=[0,10]", "data.generator.frames_per_sequence=40"]


def dfgat(command: str, *overrides: str) -> list[str]:
    return [str(BIN / command), *overrides, "hydra.job.chdir=false"]


def synth_command(root: Path) -> list[str]:
    return dfgat("dfgat-synth", *MINI, f"data.root={root}", "birds_eye_png=false")


def pairs_command(data: Path, out: Path) -> list[str]:
    return dfgat(
        "dfgat-pairs",
        MINI[0],
        f"data.root={data}",
        f"paths.pairs_dir={out}",
        "protocol=mdgat",
        "protocol.icp.enabled=true",
        "splits=[test]",
        "num_workers=1",
    )


def eval_command(data: Path, pairs_dir: Path, out: Path) -> list[str]:
    return dfgat(
        "dfgat-eval",
        MINI[0],
        f"data.root={data}",
        f"paths.pairs_dir={pairs_dir}",
        "protocol=mdgat",
        "protocol.icp.enabled=true",  # the pair lists' settings, or the lists are refused
        "methods=[icp_identity,dfgat]",
        "num_pairs=12",
        "torch_threads=1",
        f"hydra.run.dir={out}",
    )


def extract_command(data: Path, pairs_dir: Path, out: Path) -> list[str]:
    """The shipped weights' backbone over the test split's frames, two headings each."""
    from dfgat.weights import DEFAULT_WEIGHTS

    return dfgat(
        "dfgat-extract",
        MINI[0],
        f"data.root={data}",
        f"paths.pairs_dir={pairs_dir}",
        "protocol=mdgat",
        "protocol.icp.enabled=true",
        "splits=[test]",
        f"ckpt_path={DEFAULT_WEIGHTS}",
        f"cache_dir={out}",
        "headings={train:1,val:1,test:2}",
        "settings.keypoint_radius=1.5",
        "torch_threads=1",
        f"hydra.run.dir={out}_run",
    )


def run(cmd: list[str], timeout: float = 900) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


def kill_after(cmd: list[str], delay: float) -> bool:
    """Start `cmd`, SIGKILL its process group after `delay` s; True when it was still running."""
    process = subprocess.Popen(
        cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    try:
        process.wait(timeout=delay)
        return False
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        process.wait()
        return True


def files(root: Path) -> dict[str, Path]:
    skip = {".dfgat.lock"}
    return {
        str(p.relative_to(root)): p
        for p in root.rglob("*")
        if p.is_file() and p.name not in skip and "hydra" not in p.parts and not p.name.endswith(".log")
    }


def corrupted(reference: Path, candidate: Path, pattern: str) -> list[str]:
    """Files matching `pattern` that differ from the reference's, or are missing or extra."""
    ref = {k: v for k, v in files(reference).items() if Path(k).match(pattern)}
    got = {k: v for k, v in files(candidate).items() if Path(k).match(pattern)}
    bad = sorted(set(ref) ^ set(got))
    for name in set(ref) & set(got):
        if name.endswith(".csv"):
            same = _csv_rows(ref[name]) == _csv_rows(got[name])
        elif name.endswith(".npz"):  # the zip members carry their write time: compare the arrays
            same = _npz_equal(ref[name], got[name])
        else:
            same = filecmp.cmp(ref[name], got[name], shallow=False)
        if not same:
            bad.append(name)
    return bad


def _npz_equal(first: Path, second: Path) -> bool:
    import numpy as np

    try:
        with np.load(first) as a, np.load(second) as b:
            return sorted(a.files) == sorted(b.files) and all(np.array_equal(a[k], b[k]) for k in a.files)
    except (OSError, ValueError):  # unreadable: a torn file
        return False


def _csv_rows(path: Path) -> list[dict[str, str]]:
    """The rows without timings, numbers rounded to 6 significant digits (Open3D's ICP, in the
    icp_identity row, sums in parallel: its last bits vary run to run)."""

    def value(text: str) -> str:
        try:
            return f"{float(text):.6g}"
        except ValueError:
            return text

    with open(path) as handle:
        return [
            {k: value(v) for k, v in row.items() if not k.startswith("time")}
            for row in csv.DictReader(handle)
        ]


class Tally:
    def __init__(self) -> None:
        self.rows: dict[str, dict[str, int]] = {}

    def add(self, stage: str, **counts: int) -> None:
        row = self.rows.setdefault(stage, {"tried": 0, "resumed": 0, "refused": 0, "corrupted": 0})
        for key, value in counts.items():
            row[key] += value

    def print(self) -> int:
        print(f"{'stage':<12} {'tried':>6} {'resumed':>8} {'refused':>8} {'corrupted':>10}")
        total = {"tried": 0, "resumed": 0, "refused": 0, "corrupted": 0}
        for stage, row in self.rows.items():
            print(
                f"{stage:<12} {row['tried']:>6} {row['resumed']:>8} {row['refused']:>8} {row['corrupted']:>10}"
            )
            for key in total:
                total[key] += row[key]
        print(
            f"{'total':<12} {total['tried']:>6} {total['resumed']:>8} {total['refused']:>8} {total['corrupted']:>10}"
        )
        return total["corrupted"]


def killed_and_resumed(tally, stage, make_cmd, reference, folder, pattern, delays):
    for k, delay in enumerate(delays):
        target = folder / f"kill{k}"
        killed = kill_after(make_cmd(target), delay)
        done = run(make_cmd(target))
        if done.returncode != 0:
            print(f"{stage}: rerun after a kill at {delay:.1f} s failed:\n{done.stderr[-2000:]}")
        bad = corrupted(reference, target, pattern)
        for name in bad:
            print(f"{stage}: CORRUPTED {target / name}")
        tally.add(
            stage, tried=2, resumed=int(killed and done.returncode == 0 and not bad), corrupted=len(bad)
        )


def concurrent_writers(tally, stage, make_cmd, reference, target, pattern):
    """The same command twice at once into one folder: one must be refused by name, the result exact."""
    both = [
        subprocess.Popen(make_cmd(target), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        for _ in range(2)
    ]
    outcomes = [(p.wait(), p.stderr.read()) for p in both]
    refused = sum(code != 0 and "in use by" in err for code, err in outcomes)
    bad = corrupted(reference, target, pattern)
    for name in bad:
        print(f"{stage}: CORRUPTED {target / name}")
    tally.add(stage, tried=2, refused=refused, corrupted=len(bad))


def faulted_stage(tally, scratch, stage, make_cmd, pattern, delays, concurrent=True) -> Path:
    """A clean reference run of `stage` in scratch/<stage>_ref, then a kill-and-resume per delay and
    (when `concurrent`) two writers at once, each compared with the reference -> the reference folder."""
    reference = scratch / f"{stage}_ref"
    reference_run = run(make_cmd(reference))
    assert reference_run.returncode == 0, f"the reference {stage} run failed:\n{reference_run.stderr[-3000:]}"
    killed_and_resumed(tally, stage, make_cmd, reference, scratch / stage, pattern, delays)
    if concurrent:
        concurrent_writers(tally, f"{stage}_2x", make_cmd, reference, scratch / f"{stage}_two", pattern)
    return reference


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--kills", type=int, default=2, help="kills per stage")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--keep", action="store_true", help="keep the scratch folder")
    args = parser.parse_args()
    rng = random.Random(args.seed)
    scratch = Path(tempfile.mkdtemp(prefix="dfgat-faults-"))
    tally = Tally()
    start = time.time()
    try:
        # synthesis: kill mid-sequence, resume, compare every scan, pose and calibration file; two
        # writers into one root at once: one must be refused by name, the result exact
        synth = synth_command
        data = faulted_stage(
            tally,
            scratch,
            "synth",
            synth,
            "sequences/*/*/*.bin",
            [rng.uniform(3, 7) for _ in range(args.kills)],
        )
        # pair lists: kill during ICP, resume from the journal, compare the lists' rows
        pairs_ref = faulted_stage(
            tally,
            scratch,
            "pairs",
            functools.partial(pairs_command, data),
            "*.tsv",
            [rng.uniform(3, 8) for _ in range(args.kills)],
            concurrent=False,
        )
        # keypoint cache: kill mid-extraction, resume (finished entries kept), compare every entry
        faulted_stage(
            tally,
            scratch,
            "extract",
            functools.partial(extract_command, data, pairs_ref),
            "*.npz",
            [rng.uniform(8, 16) for _ in range(args.kills)],
        )
        # evaluation: kill between pairs, resume from its journal, compare pairs.csv (timings aside)
        faulted_stage(
            tally,
            scratch,
            "eval",
            functools.partial(eval_command, data, pairs_ref),
            "pairs.csv",
            [rng.uniform(6, 12) for _ in range(args.kills)],
        )

        # a full disk: a 3 MiB tmpfs (root only); the run must stop with a message, and a rerun with
        # room must finish exactly
        disk = scratch / "small_disk"
        disk.mkdir()
        mounted = run(["mount", "-t", "tmpfs", "-o", "size=3m", "tmpfs", str(disk)]).returncode == 0
        if mounted:
            try:
                full = run(synth(disk / "data"))
                message = full.returncode != 0 and "No space left" in (full.stderr + full.stdout)
                tally.add("full_disk", tried=1, refused=int(message))
                leftovers = [p for p in (disk / "data").rglob("*.tmp")]
                tally.add("full_disk", corrupted=len(leftovers))
            finally:
                run(["umount", str(disk)])
        else:
            print("full disk: skipped (cannot mount a tmpfs here)")
    finally:
        if not args.keep:
            shutil.rmtree(scratch, ignore_errors=True)
    print(f"fault injection in {time.time() - start:.0f} s (scratch {scratch})")
    return 1 if tally.print() else 0


if __name__ == "__main__":
    sys.exit(main())
