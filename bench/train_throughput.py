"""Training throughput: steps per second of each network, split by phase, and against another commit.

    python bench/train_throughput.py                     # this tree: the four networks, a table each
    python bench/train_throughput.py --against 13d3e99   # and a git worktree of 13d3e99, side by side
    python bench/train_throughput.py --networks matcher,joint --steps 30 --warmup 3
    make bench-train                                     # the same as --against 13d3e99

Each network is trained by its real entry point (`dfgat-train`, `dfgat-train-backbone`) of the tree
being measured (PYTHONPATH=<tree>/src), with that tree's experiment config, for `--warmup` + `--steps`
steps on the embedded synthetic data, validation off; bench/step_timer.py splits every step into data
loading, forward, backward, optimiser, logging and the rest, and records its loss:

    matcher        experiment=demo, 256 keypoints, gap_balanced (width 64, 5 layers, batch 8)
    matcher_paper  the same with the paper's matcher (width 128, 9 layers)
    backbone       dfgat-train-backbone experiment=backbone_transfer (0.5 m first voxel, batch 1)
    joint          experiment=joint (the shipped weights, keypoints chosen in the step, batch 1)

Data: data=synthetic_mini, protocol=dense (243 train pairs) and its keypoint cache `bench` of the
shipped backbone; `--prepare` builds whatever is missing (about 5 minutes on 2 cores). With
`--against REV` the runs alternate between the two trees network by network (same data, same
machine, same run), then the first `--loss-steps` losses of each seeded run are compared, and the
output ends with one line per network: `matcher: 0.83 -> 2.9 steps/s (3.5x)`.
Run it with nothing else heavy on the machine: the ratios are what count, the absolute figures
move with the load (the load average is printed).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
BENCH = Path(__file__).resolve().parent
PHASES = ("data", "forward", "backward", "optimiser", "logging", "other")
PROTOCOL = "dense"
CACHE_NAME = "bench"

MATCHER = [
    "experiment=demo",
    "datamodule.num_keypoints=256",
    "model/loss=gap_balanced",
    f"cache_name={CACHE_NAME}",
]
NETWORKS: dict[str, tuple[str, list[str]]] = {
    "matcher": ("dfgat.cli.train", MATCHER),
    "matcher_paper": (
        "dfgat.cli.train",
        [*MATCHER, "model.matcher.width=128", "model.matcher.gnn.num_layers=null"],
    ),
    "backbone": ("dfgat.cli.train_backbone", ["experiment=backbone_transfer", "~callbacks.real_pairs"]),
    "joint": ("dfgat.cli.train", ["experiment=joint"]),
}
# what every measured run shares: a fixed number of steps, no validation, test, checkpoint or bar
COMMON = [
    "trainer.limit_val_batches=0",
    "test=false",
    "optimized_metric=null",
    "callbacks=none",
    "+trainer.enable_checkpointing=false",
    "+trainer.enable_progress_bar=false",
    "+trainer.enable_model_summary=false",
]


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument(
        "--against", metavar="REV", help="a commit to measure side by side (a git worktree of it)"
    )
    parser.add_argument(
        "--networks", default=",".join(NETWORKS), help="comma-separated, of: " + ", ".join(NETWORKS)
    )
    parser.add_argument("--warmup", type=int, default=5, help="steps before the timed ones")
    parser.add_argument("--steps", type=int, default=45, help="timed steps")
    parser.add_argument("--loss-steps", type=int, default=50, help="first steps whose losses are compared")
    parser.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch_threads of every run, both trees (0: each experiment's own setting); 1 by default, "
        "so that a second process on a 2-core machine does not stall torch's threads",
    )
    parser.add_argument(
        "--noise-seed",
        type=int,
        metavar="SEED",
        help="also train this tree with seed=SEED: the loss curves' seed-to-seed spread, the yardstick "
        "of whether two trees' curves overlap (e.g. --steps 295 --noise-seed 1: 300-step curves)",
    )
    parser.add_argument("--data", default="synthetic_mini", help="the synthetic data config")
    parser.add_argument(
        "--data-dir", default=str(REPO / "data"), help="where the data, pairs and cache are (paths.data_dir)"
    )
    parser.add_argument(
        "--override",
        action="append",
        default=[],
        metavar="[NETWORKS:]KEY=VALUE",
        help="a Hydra override for every run, or for the comma-separated networks before a colon "
        "(e.g. trainer=gpu, backbone,joint:datamodule.voxel_size=0); repeatable",
    )
    parser.add_argument(
        "--dry-run",
        action="store_true",
        help="print each run's command and compose its config; train nothing",
    )
    parser.add_argument("--prepare", action="store_true", help="build the data, pairs and cache if missing")
    parser.add_argument("--prepare-only", action="store_true", help="build what is missing, then stop")
    parser.add_argument("--out", default=str(REPO / "logs" / "bench" / "train_throughput"))
    parser.add_argument("--python", default=sys.executable, help="the interpreter that runs both trees")
    return parser.parse_args()


def run(command: list[str], env: dict[str, str], log: Path) -> None:
    log.parent.mkdir(parents=True, exist_ok=True)
    with log.open("w") as handle:
        done = subprocess.run(command, cwd=REPO, env=env, stdout=handle, stderr=subprocess.STDOUT)
    if done.returncode:
        tail = "\n".join(log.read_text().splitlines()[-15:])
        raise SystemExit(
            f"train_throughput: {' '.join(command)} failed ({done.returncode}), see {log}:\n{tail}"
        )


def tree_env(tree: Path) -> dict[str, str]:
    """The environment a run of `tree`'s code gets: its src first, bench/ for the timer; data and logs
    resolve under this repository (DFGAT_HOME) whichever tree runs."""
    env = dict(os.environ, PYTHONPATH=f"{tree / 'src'}{os.pathsep}{BENCH}", DFGAT_HOME=str(REPO))
    env.pop("DFGAT_CONFIG_DIR", None)
    return env


def prepare(args: argparse.Namespace) -> None:
    """The data, the dense pairs and the keypoint cache the runs read; built where missing."""
    data_dir = Path(args.data_dir)
    pairs = data_dir / "pairs" / args.data / PROTOCOL
    cache = data_dir / "cache" / args.data / PROTOCOL / CACHE_NAME
    stages = [
        (data_dir / args.data, ["dfgat.cli.synth", f"data={args.data}"]),
        (
            pairs / "val.tsv",
            ["dfgat.cli.pairs", f"data={args.data}", f"protocol={PROTOCOL}", "splits=[train,val]"],
        ),
        (
            cache / "manifest.json",
            [
                "dfgat.cli.extract",
                f"data={args.data}",
                f"protocol={PROTOCOL}",
                f"ckpt_path={REPO / 'src' / 'dfgat' / 'weights' / 'dfgat_synthetic.pt'}",
                f"cache_name={CACHE_NAME}",
                "settings.keypoint_radius=1.5",
                "splits=[train,val]",
                "headings={train:2,val:1,test:1}",
                "torch_threads=1",
            ],
        ),
    ]
    for marker, (module, *overrides) in stages:
        if marker.exists():
            continue
        if not args.prepare:
            raise SystemExit(f"train_throughput: {marker} is missing; run with --prepare to build it")
        print(f"[bench] building {marker} ({module})", flush=True)
        log = Path(args.out) / "prepare" / f"{module.rsplit('.', 1)[-1]}.log"
        run(
            [args.python, "-m", module, *overrides, f"hydra.run.dir={log.parent / module}"],
            tree_env(REPO),
            log,
        )


WORKTREES = REPO / "logs" / "bench" / "worktrees"


def worktree(rev: str) -> tuple[str, Path]:
    """A detached git worktree of `rev` in logs/bench/worktrees/ (made once, reused by later runs;
    `git worktree remove logs/bench/worktrees/<hash>` drops it) -> (short hash, path)."""
    sha = subprocess.run(
        ["git", "-C", str(REPO), "rev-parse", "--short", f"{rev}^{{commit}}"], capture_output=True, text=True
    )
    if sha.returncode:
        raise SystemExit(f"train_throughput: {rev!r} is not a commit of {REPO}")
    short = sha.stdout.strip()
    path = WORKTREES / short
    if not (path / "src" / "dfgat").is_dir():
        subprocess.run(["git", "-C", str(REPO), "worktree", "prune"], check=True)
        subprocess.run(
            ["git", "-C", str(REPO), "worktree", "add", "--detach", "--force", str(path), short],
            check=True,
            capture_output=True,
        )
    return short, path


def network_overrides(args: argparse.Namespace, name: str) -> list[str]:
    """The --override entries that apply to network `name`."""
    chosen = []
    for entry in args.override:
        head, colon, rest = entry.partition(":")
        if colon and "=" not in head:
            if name in {n.strip() for n in head.split(",")}:
                chosen.append(rest)
        else:
            chosen.append(entry)
    return chosen


def run_overrides(
    args: argparse.Namespace, name: str, record: Path, extra: tuple[str, ...] = ()
) -> list[str]:
    """Every Hydra override of one measured run, the timer's included."""
    return [
        *NETWORKS[name][1],
        f"data={args.data}",
        f"protocol={PROTOCOL}",
        f"paths.data_dir={args.data_dir}",
        f"trainer.max_steps={args.warmup + args.steps}",
        *COMMON,
        *([f"torch_threads={args.threads}"] if args.threads else []),
        f"+callbacks.step_timer={{_target_:step_timer.StepTimer,out:'{record}'}}",
        *network_overrides(args, name),
        *extra,
    ]


def compose_run(module: str, overrides: list[str]) -> None:
    """Compose one run's config as its entry point would (this tree's configs): a wrong override
    fails here, before any GPU time is spent."""
    from hydra import compose, initialize_config_dir

    from dfgat.cli.common import config_dir

    config_name = {"dfgat.cli.train": "train", "dfgat.cli.train_backbone": "train_backbone"}[module]
    with initialize_config_dir(config_dir=config_dir(), version_base="1.3"):
        cfg = compose(config_name=config_name, overrides=overrides)
    print(
        f"  composed: {config_name}, tags {list(cfg.tags)}, trainer.accelerator={cfg.trainer.accelerator}, "
        f"precision={cfg.trainer.precision}, data.root={cfg.data.root}"
    )


def measure(args: argparse.Namespace, name: str, label: str, tree: Path, extra: tuple[str, ...] = ()) -> dict:
    """One network trained by one tree's entry point -> the timer's record."""
    module = NETWORKS[name][0]
    folder = Path(args.out) / label / name
    record = folder / "steps.json"
    command = [
        args.python,
        "-m",
        module,
        *run_overrides(args, name, record, extra),
        f"hydra.run.dir={folder}",
    ]
    if args.dry_run:
        print("  " + " ".join(f"'{part}'" if "{" in part or " " in part else part for part in command))
        compose_run(module, command[3:])
        return {}
    record.unlink(missing_ok=True)
    load = os.getloadavg()[0]
    start = time.perf_counter()
    run(command, tree_env(tree), folder / "run.log")
    result = json.loads(record.read_text())
    result.update(label=label, seconds=time.perf_counter() - start, load=load)
    return result


def summary(result: dict, warmup: int) -> dict:
    timed = result["steps"][warmup:]
    wall = sum(step["wall"] for step in timed)
    per_step = {phase: 1000 * sum(step[phase] for step in timed) / len(timed) for phase in PHASES}
    rate = len(timed) / wall
    batches = result.get("num_training_batches")
    return {
        "steps_per_s": rate,
        "s_per_epoch": batches / rate if batches else float("nan"),
        "batches": batches,
        "ms": per_step,
        "median_ms": 1000 * statistics.median(step["wall"] for step in timed),
    }


def print_table(name: str, rows: list[tuple[str, dict, dict]]) -> None:
    head = f"{'tree':<16}{'steps/s':>8}{'s/epoch':>9}{'ms/step':>9}{'median':>8}" + "".join(
        f"{phase:>10}" for phase in PHASES
    )
    print(f"\n{name} (ms per step by phase; s/epoch for the bench data's batches)")
    print(head)
    for label, stats, result in rows:
        ms = stats["ms"]
        print(
            f"{label:<16}{stats['steps_per_s']:>8.3f}{stats['s_per_epoch']:>9.1f}{sum(ms.values()):>9.0f}"
            f"{stats['median_ms']:>8.0f}" + "".join(f"{ms[phase]:>10.0f}" for phase in PHASES)
        )
        print(f"{'':<16}({result['seconds']:.0f} s in all, load average {result['load']:.2f} at its start)")


def loss_comparison(name: str, ours: dict, theirs: dict, steps: int) -> float:
    """Max relative difference of the first `steps` losses of two seeded runs; prints the losses."""
    a = [step["loss"] for step in ours["steps"][:steps]]
    b = [step["loss"] for step in theirs["steps"][:steps]]
    count = min(len(a), len(b))
    worst = max(abs(x - y) / max(abs(y), 1e-12) for x, y in zip(a[:count], b[:count]))
    print(f"{name}: first {count} losses, max relative difference {worst:.2e}")
    for index in (0, 1, count // 2, count - 1):
        print(f"  step {index:>3}: {theirs['label']} {b[index]:.7f}   {ours['label']} {a[index]:.7f}")
    return worst


WINDOW = 25  # steps per window of the loss-curve comparison


def window_means(result: dict, steps: int) -> list[float]:
    losses = [step["loss"] for step in result["steps"][:steps]]
    return [statistics.fmean(losses[i : i + WINDOW]) for i in range(0, len(losses) - WINDOW + 1, WINDOW)]


def curve_comparison(
    name: str, results: dict[str, dict], base: str, new: str, noise: str, steps: int
) -> None:
    """The loss curves in windows of WINDOW steps: the two trees' difference beside the seed-to-seed one."""
    curves = {label: window_means(results[label], steps) for label in (base, new, noise)}
    if not curves[base]:
        print(f"{name}: fewer than {WINDOW} steps, no curve to compare")
        return
    trees = [abs(a - b) for a, b in zip(curves[new], curves[base])]
    seeds = [abs(a - b) for a, b in zip(curves[noise], curves[new])]
    print(f"{name}: mean loss per {WINDOW} steps (first {steps} steps)")
    print(f"  {base:>14}: " + " ".join(f"{v:.4f}" for v in curves[base]))
    print(f"  {new:>14}: " + " ".join(f"{v:.4f}" for v in curves[new]))
    print(f"  {noise:>14}: " + " ".join(f"{v:.4f}" for v in curves[noise]))
    print(
        f"  |trees| mean {statistics.fmean(trees):.4f} max {max(trees):.4f};"
        f" |seeds| mean {statistics.fmean(seeds):.4f} max {max(seeds):.4f}"
    )


def main() -> None:
    args = parse_args()
    names = [name.strip() for name in args.networks.split(",") if name.strip()]
    unknown = sorted(set(names) - set(NETWORKS))
    if unknown:
        raise SystemExit(f"train_throughput: unknown networks {unknown}; expected some of {list(NETWORKS)}")
    if args.warmup + args.steps < args.loss_steps:
        args.loss_steps = args.warmup + args.steps
    out = Path(args.out)
    if args.dry_run:
        sys.path.insert(0, str(REPO / "src"))
        print(f"[bench] dry run: the commands of {', '.join(names)}, each config composed")
        for name in names:
            measure(args, name, "this", REPO)
        return
    args.prepare = args.prepare or args.prepare_only
    prepare(args)
    if args.prepare_only:
        return
    head = subprocess.run(
        ["git", "-C", str(REPO), "rev-parse", "--short", "HEAD"], capture_output=True, text=True
    )
    dirty = subprocess.run(
        ["git", "-C", str(REPO), "status", "--porcelain", "src"], capture_output=True, text=True
    )
    this = f"{head.stdout.strip() or 'this'}{'+' if dirty.stdout.strip() else ''}"
    trees = [(this, REPO)]
    if args.against:
        rev, path = worktree(args.against)
        trees.insert(0, (rev, path))
    print(
        f"[bench] {len(names)} networks x {len(trees)} trees, {args.warmup} warm-up + {args.steps} timed steps"
    )
    results: dict[str, dict[str, dict]] = {}
    for name in names:
        results[name] = {}
        for label, tree in trees:
            print(f"[bench] {name}: {label}", flush=True)
            results[name][label] = measure(args, name, label, tree)
        if args.noise_seed is not None:
            noise = f"{this} seed={args.noise_seed}"
            print(f"[bench] {name}: {noise}", flush=True)
            extra = (f"seed={args.noise_seed}",)
            results[name][noise] = measure(args, name, f"{this}_seed{args.noise_seed}", REPO, extra)
        rows = [
            (label, summary(results[name][label], args.warmup), results[name][label]) for label, _ in trees
        ]
        print_table(name, rows)
    (out / "results.json").write_text(json.dumps(results))
    if len(trees) < 2:
        return
    base, new = trees[0][0], trees[1][0]
    print(f"\nseeded losses, {base} vs {new} (acceptance: within 1e-4 relative)")
    for name in names:
        loss_comparison(name, results[name][new], results[name][base], args.loss_steps)
    if args.noise_seed is not None:
        print(f"\nloss curves, {base} vs {new}, beside {new} with seed={args.noise_seed}")
        for name in names:
            curve_comparison(
                name, results[name], base, new, f"{this} seed={args.noise_seed}", args.warmup + args.steps
            )
    print()
    for name in names:
        before = summary(results[name][base], args.warmup)["steps_per_s"]
        after = summary(results[name][new], args.warmup)["steps_per_s"]
        print(f"{name}: {before:.2f} -> {after:.2f} steps/s ({after / before:.1f}x)")


if __name__ == "__main__":
    main()
