"""The refusals of issue 34's new surfaces (recordings, --drive, recipes, user configs), tried on the
12-scan synthetic drive bench/refusals.py prepares: items 34.1 (one error line where a traceback
was), 34.2 (nothing written where it does not belong), 34.3 (an untrusted drive ends with status 3)
and 34.5 (a config folder builds nothing but what its key is for, and a secret it reads stays out of
the records). Two are runs that must succeed (exit 0): an evaluation of the user's scan folder and a
recipe reading a secret. Run through bench/refusals.py."""

from __future__ import annotations

import json
import subprocess
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import torch
from refusal_kit import DATA, Probe, command

from dfgat.data import recording_export
from dfgat.data.folder_lock import folder_lock
from dfgat.data.kitti import KittiSequence


def _messages(sequence: Path, count: int = 6) -> list[tuple[int, np.ndarray, np.ndarray | None]]:
    """(stamp ns, xyz, intensity) of the drive's first `count` scans, 0.1 s apart."""
    drive = KittiSequence(sequence)
    return [
        (recording_export.START_NS + k * 100_000_000, drive.read_scan(k).xyz, drive.read_scan(k).intensity)
        for k in range(count)
    ]


@contextmanager
def _payload_cut_short() -> Iterator[None]:
    """The exporter writing each cloud's data 7 bytes short of width x point_step."""
    original = recording_export._payload
    recording_export._payload = lambda xyz, intensity: original(xyz, intensity)[:-7]
    try:
        yield
    finally:
        recording_export._payload = original


def _overwritten(path: Path, start: int, count: int) -> None:
    data = bytearray(path.read_bytes())
    data[start : start + count] = (
        np.random.default_rng(start).integers(0, 256, count, dtype=np.uint8).tobytes()
    )
    path.write_bytes(bytes(data))


def recordings(scratch: Path) -> dict[str, Path]:
    """The damaged recordings, each written once: name -> path."""
    sequence = scratch / "data" / "sequences" / "10"
    folder = scratch / "recordings"
    folder.mkdir()
    messages = _messages(sequence)
    made: dict[str, Path] = {}

    def mcap(name: str, chosen: list) -> Path:
        path = folder / f"{name}.mcap"
        recording_export._write_mcap(path, "/points", "lidar", chosen)
        made[name] = path
        return path

    with _payload_cut_short():
        mcap("short_cloud", messages)
    backwards = list(messages)
    backwards[3] = (backwards[1][0], *backwards[3][1:])
    mcap("stamps_backwards", backwards)
    empty = list(messages)
    empty[2] = (empty[2][0], np.full((50, 3), np.nan, np.float32), None)
    mcap("no_points", empty)
    far = list(messages)
    far_xyz = far[2][1].copy()
    far_xyz[5] = [3e38, 0.0, 0.0]
    far[2] = (far[2][0], far_xyz, far[2][2])
    mcap("point_at_3e38", far)
    damaged = mcap("damaged_mcap", messages)
    _overwritten(damaged, damaged.stat().st_size // 2, 4000)  # inside a zstd chunk, the size kept
    bag = folder / "damaged_bag"
    recording_export._write_bag(bag, "/points", "lidar", messages, ros1=False)
    database = next(bag.glob("*.db3"))
    page = 4096 * (database.stat().st_size // 4096 // 2)
    intact = database.read_bytes()
    database.write_bytes(intact[:page] + bytes(4096) + intact[page + 4096 :])
    made["damaged_bag"] = bag
    noise = folder / "random_points"
    noise.mkdir()
    rng = np.random.default_rng(0)
    for k in range(4):
        np.save(noise / f"{k:03d}.npy", rng.uniform(-30, 30, (4000, 3)).astype(np.float32))
    made["random_points"] = noise
    return made


def scan_folder(scratch: Path) -> Path:
    """The user's own drive for data=folder: the drive's first four scans and three pairs with their
    ground truth (pairs.jsonl)."""
    drive = KittiSequence(scratch / "data" / "sequences" / "10", scratch / "data" / "poses" / "10.txt")
    folder = scratch / "my_drive"
    (folder / "velodyne").mkdir(parents=True)
    for k in range(4):
        np.save(folder / "velodyne" / f"{k:06d}.npy", drive.read_scan(k).xyz)
    rows = [
        {"i": i, "j": i + 1, "T_i_j": drive.relative_transform(i, i + 1)[:3].reshape(-1).tolist()}
        for i in range(3)
    ]
    (folder / "pairs.jsonl").write_text("".join(json.dumps(row) + "\n" for row in rows))
    return folder


def secret_left_in(folder: Path, secret: str) -> list[str]:
    """Every file under `folder` whose name or bytes hold `secret` (-> problems)."""
    if not folder.exists():
        return [f"{folder.name} missing"]
    found = [
        p
        for p in folder.rglob("*")
        if secret in p.name or (p.is_file() and secret.encode() in p.read_bytes())
    ]
    return [f"the secret in {p.relative_to(folder)}" for p in found[:3]]


def surface_probes(scratch: Path) -> list[Probe]:
    root, pairs = scratch / "data", scratch / "pairs"
    scan = root / "sequences" / "10" / "velodyne" / "000000.bin"
    made = recordings(scratch)

    def drive(source: Path, out: Path, *extra: str) -> Callable[[], subprocess.CompletedProcess]:
        return lambda: command("register", "--drive", str(source), "--out", str(out), *extra, cwd=scratch)

    found = [
        Probe(
            "34.1", f"--drive, {label}", drive(made[name], scratch / f"out_{name}"), scratch / f"out_{name}"
        )
        for name, label in (
            ("short_cloud", "a PointCloud2 shorter than width x point_step"),
            ("damaged_mcap", "an MCAP damaged in place (same size)"),
            ("damaged_bag", "a ROS 2 bag damaged in place (same size)"),
            ("point_at_3e38", "a recorded point at 3e38"),
        )
    ]
    far = scratch / "far_src.npy"
    cloud = np.fromfile(scan, dtype=np.float32).reshape(-1, 4)[:, :3].copy()
    cloud[7] = [0.0, 3e38, 0.0]
    np.save(far, cloud)
    found.append(
        Probe(
            "34.1",
            "register SRC REF, a point at 3e38",
            lambda: command("register", str(far), str(scan), "--out", str(scratch / "far_out/"), cwd=scratch),
            scratch / "far_out",
        )
    )
    held = scratch / "held"

    def second_drive() -> subprocess.CompletedProcess:
        with folder_lock(held, "dfgat-register --drive"):
            return drive(made["damaged_mcap"], held)()

    found.append(Probe("34.1", "--drive, a second run on one --out", second_drive, held))
    user_configs = scratch / "my_conf"
    (user_configs / "data").mkdir(parents=True)
    (user_configs / "data" / "mine.yaml").write_text("name: mine\n  root: [1, 2\nsplits: : :\n")
    found.append(
        Probe(
            "34.1",
            "eval, a DFGAT_CONFIG_DIR file that is not YAML",
            lambda: command(
                "eval",
                "data=mine",
                f"hydra.run.dir={scratch / 'yaml_run'}",
                cwd=scratch,
                env={"DFGAT_CONFIG_DIR": str(user_configs)},
            ),
            scratch / "yaml_run",
        )
    )
    # 34.2: the user's files and folders
    mine = scratch / "mine"
    mine.mkdir()
    for name in ("poses_kitti.txt", "poses_tum.txt", "summary.json"):
        (mine / name).write_text(f"the user's own {name}\n")
    found.append(
        Probe("34.2", "--drive onto the user's poses and summary", drive(made["damaged_mcap"], mine), mine)
    )
    for name, label in (
        ("stamps_backwards", "stamps going backwards"),
        ("no_points", "a message with no points"),
    ):
        out = scratch / f"out_{name}"
        found.append(Probe("34.2", f"--drive refused half-way: {label}", drive(made[name], out), out))
    found.append(
        Probe(
            "34.2",
            "--drive, a missing recording",
            drive(scratch / "nothing.mcap", scratch / "out_missing"),
            scratch / "out_missing",
        )
    )
    if not torch.cuda.is_available():
        found.append(
            Probe(
                "34.2",
                "--drive --device cuda without CUDA",
                drive(made["damaged_mcap"], scratch / "out_cuda", "--device", "cuda"),
                scratch / "out_cuda",
            )
        )
    area = scratch / "recipe_area"
    for label, value in (("'..'", "../escaped"), ("an absolute path", str(scratch / "escaped_abs"))):
        found.append(
            Probe(
                "34.2",
                f"recipe, a step dir with {label}",
                lambda value=value: command(
                    "recipe", "recipe=demo", f"runs={area / 'runs'}", f"+steps.synth.dir={value}", cwd=scratch
                ),
                area,
            )
        )
    # 34.3: a drive no registration can trust ends with status 3, its source untouched
    found.append(
        Probe(
            "34.3",
            "--drive of random points (status 3)",
            drive(made["random_points"], scratch / "out_noise"),
            made["random_points"],
            exit_status=3,
        )
    )
    # 34.5: a callbacks entry naming a function is refused before it is built
    stolen = scratch / "stolen"
    stolen.mkdir()
    found.append(
        Probe(
            "34.5",
            "train, callbacks entry _target_=shutil.copyfile",
            lambda: command(
                "train_backbone",
                *DATA,
                f"data.root={root}",
                f"paths.pairs_dir={pairs}",
                "+callbacks.steal._target_=shutil.copyfile",
                f"+callbacks.steal.src={scan}",
                f"+callbacks.steal.dst={stolen / 'copy.bin'}",
                f"hydra.run.dir={scratch / 'train_run'}",
                cwd=scratch,
            ),
            stolen,
        )
    )
    # 34.2 and 34.5, runs that must succeed: an evaluation of the user's folder writes nothing into it
    # (its content hashes live in the run folder); a recipe reading a secret from the environment
    # keeps the value out of its step records, the jobs' configs and every folder name
    mine_drive = scan_folder(scratch)
    found.append(
        Probe(
            "34.2",
            "eval data=folder (exit 0): the user's folder untouched",
            lambda: command(
                "eval",
                "data=folder",
                f"data.root={mine_drive}",
                "methods=[icp_identity]",
                "torch_threads=1",
                f"hydra.run.dir={scratch / 'folder_run'}",
                cwd=scratch,
            ),
            mine_drive,
            exit_status=0,
        )
    )
    secret = "s3cret-token-4711"
    recipes = scratch / "my_recipes"
    (recipes / "recipe").mkdir(parents=True)
    overrides = [*DATA, f"data.root={root}", f"paths.pairs_dir={pairs}", "methods=[icp_identity]"]
    overrides.append("+note=${oc.env:DFGAT_BENCH_TOKEN}")
    (recipes / "recipe" / "with_secret.yaml").write_text(
        "# @package _global_\n"
        f"name: with_secret\nruns: {scratch / 'secret_runs'}\n"
        f"steps:\n  eval:\n    stage: evaluate\n    overrides: {json.dumps(overrides)}\n"
    )
    (recipes / "recipe" / "not_yaml.yaml").write_text("name: not_yaml\nsteps: [a: {b\n")
    found.append(
        Probe(
            "34.1",
            "recipe, a DFGAT_CONFIG_DIR recipe that is not YAML",
            lambda: command("recipe", "recipe=not_yaml", cwd=scratch, env={"DFGAT_CONFIG_DIR": str(recipes)}),
            recipes,
        )
    )
    found.append(
        Probe(
            "34.5",
            "recipe, a step reading ${oc.env:...} (exit 0): no secret kept",
            lambda: command(
                "recipe",
                "recipe=with_secret",
                cwd=scratch,
                env={"DFGAT_CONFIG_DIR": str(recipes), "DFGAT_BENCH_TOKEN": secret},
            ),
            recipes,
            exit_status=0,
            also=lambda: secret_left_in(scratch / "secret_runs", secret),
        )
    )
    return found
