"""The refusals of issue 25 (items 1-7) and issue 34 (items 1-5: bench/refusals_surfaces.py), each tried
the way a user would meet it: one row per probe, "refused cleanly" when the command exits with the
status it must (2, a user error; 3, a drive no registration can trust), says why on one line of
stderr, and leaves the folder or file it was pointed at byte-identical. A row's item is
<issue>.<item>: 25.1-25.7; 34.1 one error line where a traceback was, 34.2 nothing written where it
does not belong, 34.3 an untrusted drive, 34.4 bundles (a closed schema, finite float weights,
bounded sizes, a zip bomb), 34.5 a config folder that builds only what its key is for.

    python bench/refusals.py            # about 2 minutes on 2 cores (a 12-scan synthetic drive)
    python bench/refusals.py --keep     # keep the scratch folder and print where it is

Runs the commands as `python -m dfgat.cli.<command>` with this interpreter, so PYTHONPATH picks the
code under test. Exit status 0 when every row is refused cleanly, 1 otherwise.
"""

from __future__ import annotations

import argparse
import os
import shutil
import struct
import subprocess
import sys
import tempfile
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from refusal_kit import DATA, Probe, command, run_module, verdict
from refusals_surfaces import surface_probes

from dfgat.data.folder_lock import folder_lock
from dfgat.weights import DEFAULT_WEIGHTS


def bundle_with(scratch: Path, name: str, change: Callable[[dict], None]) -> Path:
    bundle = torch.load(DEFAULT_WEIGHTS, weights_only=True)
    change(bundle)
    path = scratch / f"{name}.pt"
    torch.save(bundle, path)
    return path


class RunsCode:
    def __reduce__(self):
        return (os.system, ("echo this bundle ran code",))


# float16 elements of the zip bomb's stand-in storage: a length no other number of the pickle has
STAND_IN_ELEMENTS = 1_234_567


def zip_bomb(scratch: Path, inflated: int = 2 << 30) -> Path:
    """The shipped bundle with one matcher weight a view into `inflated` bytes of zeros (torch.load
    inflates a storage whole), every record deflated: about 9 MB on disk. The zeros are never held in
    memory: the bundle is saved with a stand-in storage, the pickle's record of its length rewritten,
    and the zeros streamed into the deflated record."""
    bundle = torch.load(DEFAULT_WEIGHTS, weights_only=True)
    name, weight = next((n, t) for n, t in bundle["matcher_state"].items() if t.dim() == 2)
    stand_in = torch.zeros(STAND_IN_ELEMENTS, dtype=weight.dtype)
    stand_in[: weight.numel()] = weight.flatten()
    bundle["matcher_state"][name] = stand_in[: weight.numel()].view(weight.shape)
    saved_path, path = scratch / "stand_in.pt", scratch / "zip_bomb.pt"
    torch.save(bundle, saved_path)
    length = struct.pack("<i", inflated // weight.element_size())  # pickle's BININT: "J", 4 bytes
    chunk = bytes(1 << 24)
    # level 1: the fastest, and zeros still shrink 200-fold
    with (
        zipfile.ZipFile(saved_path) as saved,
        zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as bomb,
    ):
        for record in saved.infolist():
            data = saved.read(record)
            if record.filename.endswith("/data.pkl"):
                data = data.replace(b"J" + struct.pack("<i", STAND_IN_ELEMENTS), b"J" + length)
            if record.file_size != STAND_IN_ELEMENTS * weight.element_size():
                bomb.writestr(record.filename, data)
                continue
            with bomb.open(record.filename, "w", force_zip64=True) as stream:
                stream.write(data)
                left = inflated - len(data)
                for _ in range(left // len(chunk)):
                    stream.write(chunk)
                stream.write(bytes(left % len(chunk)))
    saved_path.unlink()
    return path


def probes(scratch: Path) -> list[Probe]:
    root, pairs, run = scratch / "data", scratch / "pairs", scratch / "run"
    data = [*DATA, f"data.root={root}", f"paths.pairs_dir={pairs}"]
    scan = root / "sequences" / "10" / "velodyne" / "000000.bin"

    def evaluate(*extra: str, folder: Path = run) -> Callable[[], subprocess.CompletedProcess]:
        return lambda: command("eval", *data, *extra, f"hydra.run.dir={folder}", cwd=scratch)

    def register(weights: Path, *extra: str) -> Callable[[], subprocess.CompletedProcess]:
        return lambda: command(
            "register",
            str(scan),
            str(scan),
            "--weights",
            str(weights),
            "--out",
            str(scratch / "out/"),
            *extra,
            cwd=scratch,
        )

    def while_locked() -> subprocess.CompletedProcess:
        with folder_lock(run, "bench/refusals.py"):
            return evaluate("methods=[icp_identity]")()

    def stale_scan() -> subprocess.CompletedProcess:
        # the scan rewritten at the same size, 3 m along x: the pair list's ground truth is stale
        original = scan.read_bytes()
        points = np.frombuffer(original, np.float32).reshape(-1, 4).copy()
        points[:, 0] += 3.0
        scan.write_bytes(points.tobytes())
        try:
            return evaluate("methods=[icp_identity]", folder=scratch / "stale")()
        finally:
            scan.write_bytes(original)

    def retrained_checkpoint() -> subprocess.CompletedProcess:
        # retrained at the same path and size: the finished run's records came from the old one
        checkpoint = scratch / "matcher.ckpt"
        checkpoint.write_bytes(b"epoch 2")
        return evaluate("methods=[icp_identity]", f"matcher_ckpt={checkpoint}", folder=scratch / "run_ckpt")()

    inference = lambda key, value: lambda b: b["inference"].__setitem__(key, value)  # noqa: E731
    bundles = {
        "inference='abc'": lambda b: b.__setitem__("inference", "abc"),
        "num_keypoints=-5": inference("num_keypoints", -5),
        "num_keypoints=0": inference("num_keypoints", 0),
        "num_keypoints='many'": inference("num_keypoints", "many"),
        "backbone_state=[1,2]": lambda b: b.__setitem__("backbone_state", [1, 2]),
        "metadata='abc'": lambda b: b.__setitem__("metadata", "abc"),
        "a code-running pickle": lambda b: b["metadata"].__setitem__("x", RunsCode()),
        "a state_dict of other shapes": lambda b: b["matcher_state"].__setitem__(
            next(iter(b["matcher_state"])), torch.zeros(3)
        ),
    }
    found = [
        Probe("25.1", "eval, other settings (methods=[dfgat])", evaluate("methods=[dfgat]"), run),
        Probe("25.1", "eval, the folder locked by another run", while_locked, run),
    ]
    for index, (name, change) in enumerate(bundles.items()):
        path = bundle_with(scratch, f"bundle{index}", change)
        found.append(Probe("25.2", f"register, bundle {name}", register(path), scratch / "out"))
    weights = bundle_with(scratch, "eval_bundle", inference("num_keypoints", 0))
    found.append(
        Probe(
            "25.2",
            "eval, bundle num_keypoints=0",
            evaluate("methods=[dfgat]", f"weights={weights}", folder=scratch / "b"),
            scratch / "b",
        )
    )
    report = run / "report"
    found.append(
        Probe(
            "25.3",
            "report over an existing report without --force",
            lambda: command("report", str(run), "--out", str(report), cwd=scratch),
            report,
        )
    )
    found += [
        Probe("25.4", "eval num_pair=2", evaluate("num_pair=2"), run),
        Probe("25.4", "eval protocol=standrd", evaluate("protocol=standrd"), run),
        Probe(
            "25.4",
            "synth sensor=hdl65",
            lambda: command("synth", *data[:1], f"data.root={root}", "sensor=hdl65", cwd=scratch),
            root,
        ),
        Probe(
            "25.4",
            "eval hydra.run.dir unwritable (/dev/null/run)",
            evaluate(folder=Path("/dev/null/run")),
            run,
        ),
        Probe(
            "25.4",
            "register, a missing scan",
            lambda: command("register", "nowhere.bin", str(scan), cwd=scratch),
            root,
        ),
        Probe("25.5", "eval, a scan rewritten at the same size (x + 3 m)", stale_scan, pairs),
        Probe(
            "25.6",
            "synth data.generator.frames_per_sequence=-3",
            lambda: command(
                "synth", *data[:1], f"data.root={root}", "data.generator.frames_per_sequence=-3", cwd=scratch
            ),
            root,
        ),
        Probe(
            "25.6",
            "synth data.sequences=[-1]",
            lambda: command("synth", *data[:1], f"data.root={root}", "data.sequences=[-1]", cwd=scratch),
            root,
        ),
        Probe(
            "25.7",
            "eval, matcher_ckpt retrained at the same path",
            retrained_checkpoint,
            scratch / "run_ckpt",
        ),
    ]
    # issue 34, item 4: before, each was loaded (exit 3 or a "registered" pose), ran 107 s at 4.4 GB,
    # asked 160 GB, never ended, or was inflated to 2 GB before it was refused
    in_config = lambda entry, key, value: lambda b: b[entry].__setitem__(key, value)  # noqa: E731

    def spoiled_weight(spoil: Callable[[torch.Tensor], torch.Tensor]) -> Callable[[dict], None]:
        def change(bundle: dict) -> None:
            name = next(n for n, t in bundle["matcher_state"].items() if t.dim() == 2)
            bundle["matcher_state"][name] = spoil(bundle["matcher_state"][name])

        return change

    closed_schema = {
        "with an extra entry": lambda b: b.__setitem__("extra", 1),
        "with an int64 weight": spoiled_weight(lambda weight: weight.long()),
        "with a NaN weight": spoiled_weight(lambda weight: torch.full_like(weight, float("nan"))),
        "with a bool weight": spoiled_weight(lambda weight: weight > 0),
        "with a complex weight": spoiled_weight(lambda weight: weight.to(torch.complex64)),
        "with an all-inf weight": spoiled_weight(lambda weight: torch.full_like(weight, float("inf"))),
        "patch_size=10**7": inference("patch_size", 10**7),
        "first_voxel_size=-0.5": in_config("backbone_config", "first_voxel_size", -0.5),
        "num_keypoints=10**9": inference("num_keypoints", 10**9),
        "matcher width 200,000": in_config("matcher_config", "width", 200_000),
        "sinkhorn_iterations=10**9": in_config("matcher_config", "sinkhorn_iterations", 10**9),
    }
    spoiled = {
        name: bundle_with(scratch, f"closed{i}", change)
        for i, (name, change) in enumerate(closed_schema.items())
    }
    found += [
        Probe("34.4", f"register, bundle {name}", register(path), scratch / "out")
        for name, path in spoiled.items()
    ]
    bomb = zip_bomb(scratch)
    found.append(Probe("34.4", "register, a zip bomb (2 GiB deflated)", register(bomb), scratch / "out"))
    extra = spoiled["with an extra entry"]
    found += [
        Probe(
            "34.4",
            "eval weights=, a bundle with an extra entry",
            evaluate("methods=[dfgat]", f"weights={extra}", folder=scratch / "b"),
            scratch / "b",
        ),
        Probe(
            "34.4",
            "python -m dfgat.weights show, the extra entry",
            lambda: run_module("dfgat.weights", "show", str(extra), cwd=scratch),
            extra,
        ),
        Probe(
            "34.4",
            "python -m dfgat.weights export, the zip bomb",
            lambda: run_module(
                "dfgat.weights",
                "export",
                "--backbone",
                str(bomb),
                "--matcher",
                str(DEFAULT_WEIGHTS),
                "--out",
                str(scratch / "exported.pt"),
                cwd=scratch,
            ),
            scratch / "exported.pt",
        ),
    ]
    return found


def prepare(scratch: Path) -> None:
    """A 12-scan drive (sequence 10), its pair lists, one finished evaluation in run/ and one with a
    matcher checkpoint in run_ckpt/."""
    root, pairs = scratch / "data", scratch / "pairs"
    (scratch / "matcher.ckpt").write_bytes(b"epoch 1")
    steps = [
        (
            "synth",
            "data=synthetic_mini",
            f"data.root={root}",
            "data.sequences=[10]",
            "data.generator.frames_per_sequence=12",
            "birds_eye_png=false",
            f"hydra.run.dir={scratch / 'synth'}",
        ),
        (
            "pairs",
            *DATA[:2],
            f"data.root={root}",
            f"paths.pairs_dir={pairs}",
            "num_workers=1",
            f"hydra.run.dir={scratch / 'pairs_run'}",
        ),
        (
            "eval",
            *DATA,
            f"data.root={root}",
            f"paths.pairs_dir={pairs}",
            "methods=[icp_identity]",
            f"hydra.run.dir={scratch / 'run'}",
        ),
        (
            "eval",
            *DATA,
            f"data.root={root}",
            f"paths.pairs_dir={pairs}",
            "methods=[icp_identity]",
            f"matcher_ckpt={scratch / 'matcher.ckpt'}",
            f"hydra.run.dir={scratch / 'run_ckpt'}",
        ),
    ]
    for name, *arguments in steps:
        done = command(name, *arguments, cwd=scratch)
        if done.returncode != 0:
            raise SystemExit(f"preparing: dfgat-{name} failed:\n{done.stderr[-2000:]}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--keep", action="store_true", help="keep the scratch folder")
    parser.add_argument("--only", default="", help="run the probes whose name holds this text")
    args = parser.parse_args()
    scratch = Path(tempfile.mkdtemp(prefix="dfgat-refusals-"))
    try:
        prepare(scratch)
        found = [p for p in probes(scratch) + surface_probes(scratch) if args.only in p.name]
        rows = [(probe, *verdict(probe)) for probe in found]
    finally:
        if args.keep:
            print(f"scratch folder: {scratch}")
        else:
            shutil.rmtree(scratch, ignore_errors=True)
    width = max(len(probe.name) for probe, *_ in rows)
    for probe, outcome, said in rows:
        print(f"item {probe.item:<4}  {probe.name:<{width}}  {outcome}  | {said[:110]}")
    refusals = [outcome for probe, outcome, _ in rows if probe.refusal]
    runs = [outcome for probe, outcome, _ in rows if not probe.refusal]
    refused, ran = refusals.count("refused cleanly"), runs.count("ran cleanly")
    print(f"{refused} of {len(refusals)} refused cleanly")
    print(f"{ran} of {len(runs)} ran cleanly (exit 0, the user's files and records as they must be)")
    return 0 if refused == len(refusals) and ran == len(runs) else 1


if __name__ == "__main__":
    sys.exit(main())
