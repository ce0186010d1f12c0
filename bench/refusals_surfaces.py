"""The refusals of issue 34's new surfaces (recordings, --drive, recipes, user configs), tried on the
12-scan synthetic drive bench/refusals.py prepares: items 34.1 (one error line where a traceback
was), 34.2 (nothing written where it does not belong), 34.3 (an untrusted drive ends with status 3)
and 34.5 (a config folder builds nothing but what its key is for). Run through bench/refusals.py."""

from __future__ import annotations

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
    return found
