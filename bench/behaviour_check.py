"""Behaviour unchanged: the same figures from this tree and from another commit, side by side.

    python bench/behaviour_check.py --against 8cf8145           # about 20 minutes on 2 cores
    python bench/behaviour_check.py --against 8cf8145 --skip-demo

For each tree (a git worktree of REV, and this checkout), in its own folder under --out, with the
tree's own code (PYTHONPATH=<tree>/src) and configs:
  demo      what `make demo` runs (scripts/demo.sh where the tree has it, else dfgat-recipe recipe=demo):
            the synthetic test drives, their pairs, dfgat-eval of every default method;
  eval      dfgat-eval on the first --pairs synthetic test pairs, every source at a random heading,
            with the dense and keypoint rows;
  register  dfgat-register on the two real HDL-64E scans in ../shared/data/real/hdl64 (skipped
            when absent);
  drive     dfgat-register --drive of one synthetic ROS 2 bag (written once, by this checkout, under
            --out: 24 frames of synthetic_mini drive 0, every second one), registration odometry;
            with --deterministic-drive, `--deterministic` on both sides (a REV from 44419eb on),
            whose poses must then be equal bit for bit.
Then every per-pair CSV is compared column by column, timing columns (time_*) left out, the two
transforms of dfgat-register bit by bit, and the drive's poses_kitti.txt byte for byte. Exit status 1 when anything differs. The rows of --vary
methods (default kiss_matcher: the KISS-Matcher library's answer changes from call to call within
one process and one commit) are counted apart and not compared. --compare-only compares the outputs
an earlier run left in --out.
"""

from __future__ import annotations

import argparse
import csv
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SHARED_HDL64 = REPO.parent / "shared" / "data" / "real" / "hdl64" / "velodyne"
WORKTREES = REPO / "logs" / "bench" / "worktrees"
VENV_BIN = Path(sys.executable).parent
DRIVE_NOISE = 1e-12  # poses' largest difference two runs of one tree's --drive can show (see below)


def worktree(rev: str) -> tuple[str, Path]:
    """A detached git worktree of `rev` (made once under logs/bench/worktrees/, reused)."""
    short = subprocess.run(
        ["git", "-C", str(REPO), "rev-parse", "--short", rev], capture_output=True, text=True, check=True
    ).stdout.strip()
    path = WORKTREES / short
    if not path.is_dir():
        WORKTREES.mkdir(parents=True, exist_ok=True)
        subprocess.run(["git", "-C", str(REPO), "worktree", "prune"], check=True)
        subprocess.run(
            ["git", "-C", str(REPO), "worktree", "add", "--detach", "--force", str(path), short], check=True
        )
    return short, path


def tree_env(tree: Path) -> dict[str, str]:
    """The environment that runs `tree`'s code with `tree`'s configs. The configs are the package
    dfgat.conf, which this checkout's editable install maps to its own conf/: a worktree whose
    configs sit at its top level gets the link src/dfgat/conf -> conf, so that its code imports its
    own (DFGAT_CONFIG_DIR would only add them to this checkout's, new keys and options included)."""
    env = dict(os.environ, PYTHONPATH=str(tree / "src"), DFGAT_BIN=str(VENV_BIN), OMP_NUM_THREADS="1")
    env.pop("DFGAT_HOME", None)
    env.pop("DFGAT_CONFIG_DIR", None)
    link = tree / "src" / "dfgat" / "conf"
    if tree.resolve() != REPO.resolve() and (tree / "conf" / "__init__.py").is_file() and not link.exists():
        link.symlink_to(tree / "conf", target_is_directory=True)
    return env


def run(command: list[str], cwd: Path, env: dict[str, str], log: Path) -> None:
    start = time.monotonic()
    with log.open("a") as out:
        out.write(f"$ {' '.join(command)}\n")
        out.flush()
        done = subprocess.run(command, cwd=cwd, env=env, stdout=out, stderr=subprocess.STDOUT)
    print(f"  {' '.join(command[:4])} ... ({time.monotonic() - start:.0f} s)", flush=True)
    if done.returncode != 0:
        raise SystemExit(
            f"behaviour_check: {command[:4]} failed in {cwd} (exit {done.returncode}): see {log}"
        )


def drive_bag(out: Path) -> Path:
    """The synthetic ROS 2 bag both trees register (made once, with this checkout's code)."""
    bag = out / "drive_input" / "drive_bag"
    if not bag.exists():
        code = (
            "import sys; from pathlib import Path; sys.path.insert(0, 'bench');"
            "from recording_drive import synthesise; from dfgat.data.kitti import KittiOdometry;"
            "from dfgat.data.recording_export import export_drive;"
            f"root = Path({str(out / 'drive_input' / 'synthetic')!r}); synthesise(root, 0, 24);"
            f"export_drive(KittiOdometry(root)[0].directory, Path({str(bag)!r}), 'rosbag2', every=2)"
        )
        subprocess.run([sys.executable, "-c", code], cwd=REPO, check=True)
    return bag


def figures(
    tree: Path,
    folder: Path,
    pairs: int,
    demo: bool,
    bag: Path | None = None,
    drive_flags: tuple[str, ...] = (),
) -> None:
    """Run the demo, the turned evaluation, dfgat-register and (with `bag`) dfgat-register --drive of
    `tree` into `folder`."""
    folder.mkdir(parents=True, exist_ok=True)
    env, log, python = tree_env(tree), folder / "commands.log", sys.executable
    if demo:
        demo_script = tree / "scripts" / "demo.sh"
        if demo_script.is_file():
            run(["bash", str(demo_script)], folder, env, log)
        else:
            run([python, "-m", "dfgat.cli.recipe", "recipe=demo"], folder, env, log)
    else:  # the turned evaluation needs the demo's test drives and pairs
        run(
            [python, "-m", "dfgat.cli.synth", "data=synthetic_demo", "data.sequences=[8,9,10]"],
            folder,
            env,
            log,
        )
        run([python, "-m", "dfgat.cli.pairs", "data=synthetic_demo", "splits=[test]"], folder, env, log)
    methods = "methods=[fpfh_ransac,keypoints_ransac,dense_ransac,dfgat,dfgat_icp]"
    eval_command = [
        "data=synthetic_demo",
        f"num_pairs={pairs}",
        "robustness=true",
        methods,
        "torch_threads=1",
    ]
    run([python, "-m", "dfgat.cli.eval", *eval_command, "hydra.run.dir=logs/eval_turned"], folder, env, log)
    scans = sorted(SHARED_HDL64.glob("*.bin"))
    if len(scans) >= 2:
        out = folder / "logs" / "register" / "pose"
        register = [python, "-m", "dfgat.cli.register", str(scans[1]), str(scans[0]), "--threads", "1"]
        run([*register, "--out", str(out), "--force"], folder, env, log)
    if bag is not None:
        drive = [
            python,
            "-m",
            "dfgat.cli.register",
            "--drive",
            str(bag),
            "--out",
            str(folder / "logs" / "drive"),
        ]
        run([*drive, "--threads", "1", *drive_flags], folder, env, log)


def read_rows(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    with path.open() as handle:
        reader = csv.DictReader(handle)
        return list(reader.fieldnames or []), list(reader)


def compare_csv(name: str, before: Path, after: Path, vary: set[str]) -> bool:
    (columns_a, rows_a), (columns_b, rows_b) = read_rows(before), read_rows(after)
    kept = [c for c in columns_a if not c.startswith("time")]
    if [c for c in columns_b if not c.startswith("time")] != kept or len(rows_a) != len(rows_b):
        print(
            f"{name}: DIFFERENT layout ({len(rows_a)} vs {len(rows_b)} rows; columns {kept} vs {columns_b})"
        )
        return False
    if [a.get("method") for a in rows_a] != [b.get("method") for b in rows_b]:
        print(f"{name}: DIFFERENT rows (methods or their order)")
        return False
    varying = [i for i, a in enumerate(rows_a) if a.get("method") in vary]
    if varying:
        cells = sum(rows_a[i][c] != rows_b[i][c] for i in varying for c in kept)
        print(
            f"{name}: {len(varying)} rows of {sorted(vary)} not compared ({cells} cells differ; they vary run to run)"
        )
    rows_a = [a for a in rows_a if a.get("method") not in vary]
    rows_b = [b for b in rows_b if b.get("method") not in vary]
    differing = [(i, c) for i, (a, b) in enumerate(zip(rows_a, rows_b)) for c in kept if a[c] != b[c]]
    if differing:
        i, c = differing[0]
        print(
            f"{name}: DIFFERENT in {len(differing)} cells, first: row {i} {c}: {rows_a[i][c]} vs {rows_b[i][c]}"
        )
        return False
    print(f"{name}: same ({len(rows_a)} rows x {len(kept)} non-timing columns)")
    return True


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--against", required=True, metavar="REV", help="the commit to compare with")
    parser.add_argument("--out", default=str(REPO / "logs" / "behaviour"), help="where both trees run")
    parser.add_argument("--pairs", type=int, default=10, help="pairs of the turned evaluation")
    parser.add_argument("--skip-demo", action="store_true", help="leave make demo's evaluation out")
    parser.add_argument("--skip-drive", action="store_true", help="leave dfgat-register --drive out")
    parser.add_argument(
        "--vary", default="kiss_matcher", help="methods whose rows are not compared (comma list)"
    )
    parser.add_argument(
        "--compare-only", action="store_true", help="compare what an earlier run left in --out"
    )
    parser.add_argument(
        "--deterministic-drive",
        action="store_true",
        help="register the drive with --deterministic on both sides (REV must have it): bit for bit or not",
    )
    args = parser.parse_args(argv)
    short, tree = worktree(args.against)
    head = subprocess.run(
        ["git", "-C", str(REPO), "rev-parse", "--short", "HEAD"], capture_output=True, text=True
    ).stdout.strip()
    out = Path(args.out)
    sides = {"before": (tree, out / f"before_{short}"), "after": (REPO, out / f"after_{head}")}
    vary = {name for name in args.vary.split(",") if name}
    bag = None if args.skip_drive else drive_bag(out)
    for label, (source, folder) in sides.items():
        if not args.compare_only:
            print(f"[behaviour] {label}: {source}", flush=True)
            flags = ("--deterministic",) if args.deterministic_drive else ()
            figures(source, folder, args.pairs, demo=not args.skip_demo, bag=bag, drive_flags=flags)
    (_, before), (_, after) = sides["before"], sides["after"]
    same = True
    if not args.skip_demo:
        same &= compare_csv(
            "make demo, pairs.csv",
            before / "logs/demo/eval/pairs.csv",
            after / "logs/demo/eval/pairs.csv",
            vary,
        )
    same &= compare_csv(
        f"dfgat-eval {args.pairs} turned pairs, pairs.csv",
        before / "logs/eval_turned/pairs.csv",
        after / "logs/eval_turned/pairs.csv",
        vary,
    )
    poses = [side / "logs/register/pose.npy" for side in (before, after)]
    if all(p.is_file() for p in poses):
        a, b = (np.load(p) for p in poses)
        identical = bool(np.array_equal(a, b))
        print(
            f"dfgat-register on the real HDL-64E pair: {'same transform, bit for bit' if identical else f'DIFFERENT (max {np.abs(a - b).max():.3g})'}"
        )
        same &= identical
    else:
        print("dfgat-register on the real HDL-64E pair: skipped (../shared/data/real/hdl64 absent)")
    if bag is not None:
        a, b = (np.loadtxt(side / "logs/drive/poses_kitti.txt") for side in (before, after))
        if a.shape == b.shape and np.array_equal(a, b):
            print("dfgat-register --drive of a synthetic bag: same poses, bit for bit")
        elif args.deterministic_drive:
            print(
                f"dfgat-register --drive --deterministic of a synthetic bag: DIFFERENT (max {np.abs(a - b).max() if a.shape == b.shape else 'shape'})"
            )
            same = False
        else:
            # the drive's ICP (Open3D, threaded) is not bit-reproducible run to run: two runs of one
            # tree differed by 3e-15 (2026-12-23); a difference at that level is not a change of code
            gap = float(np.abs(a - b).max()) if a.shape == b.shape else float("inf")
            noise = gap <= DRIVE_NOISE
            print(
                f"dfgat-register --drive of a synthetic bag: poses differ by at most {gap:.3g} "
                f"({'within the run-to-run noise, not bit for bit' if noise else 'DIFFERENT'})"
            )
            same &= noise
    print(f"[behaviour] {short} -> {head}: {'unchanged' if same else 'CHANGED'}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
