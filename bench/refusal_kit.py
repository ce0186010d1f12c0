"""What bench/refusals.py and bench/refusals_surfaces.py share: running a dfgat command the way a user
would (a subprocess of this interpreter, so PYTHONPATH picks the code under test), and the verdict
on one probe: the exit status it must end with, one line of stderr, and the folder or file it was
pointed at byte-identical. A probe that is not a refusal (a run that must succeed without writing into
the user's folder or keeping a secret in its records) ends with 0 and may print what it likes."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from dfgat.data.folder_lock import LOCK_NAME

# the prepared drive: synthetic_mini's sequence 10, every split of it
DATA = ["data=synthetic_mini", "protocol.splits={train:[10],val:[10],test:[10]}", "torch_threads=1"]


def command(
    name: str, *arguments: str, cwd: Path, env: dict[str, str] | None = None
) -> subprocess.CompletedProcess:
    return run_module(f"dfgat.cli.{name}", *arguments, cwd=cwd, env=env)


def run_module(
    module: str, *arguments: str, cwd: Path, env: dict[str, str] | None = None
) -> subprocess.CompletedProcess:
    env = {**os.environ, "HYDRA_FULL_ERROR": "0", "OMP_NUM_THREADS": "1", **(env or {})}
    return subprocess.run(
        [sys.executable, "-m", module, *arguments],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=env,
        timeout=600,
    )


def contents(path: Path) -> dict[str, bytes]:
    """Every file under `path` (or `path` itself) by its relative name -> its bytes."""
    if path.is_file():
        return {path.name: path.read_bytes()}
    return {str(p.relative_to(path)): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()}


@dataclass
class Probe:
    """One refusal: `item` names the issue's item ('25.3', '34.4'), `watched` the folder or file that
    must stay byte-identical, `exit_status` the status the command must end with (2, a user error; 3,
    a pose that cannot be trusted; 0, a run that must succeed), `also` any further check on what the
    run left (-> the problems it found)."""

    item: str
    name: str
    run: Callable[[], subprocess.CompletedProcess]
    watched: Path
    exit_status: int = 2
    also: Callable[[], list[str]] | None = None

    @property
    def refusal(self) -> bool:
        return self.exit_status != 0


def verdict(probe: Probe) -> tuple[str, str]:
    before = contents(probe.watched) if probe.watched.exists() else {}
    result = probe.run()
    after = contents(probe.watched) if probe.watched.exists() else {}
    if before.get(LOCK_NAME) is None and after.get(LOCK_NAME) == b"":
        after.pop(LOCK_NAME)  # the empty lock file a run leaves in a new folder: no content of its own
    lines = result.stderr.strip().splitlines()
    problems = []
    if result.returncode != probe.exit_status:
        problems.append(f"exit {result.returncode}")
    if probe.refusal and len(lines) != 1:
        problems.append(f"{len(lines)} lines")
    if after != before:
        changed = sorted(k for k in set(before) | set(after) if before.get(k) != after.get(k))
        problems.append(f"changed {', '.join(changed[:3])}")
    if probe.also is not None:
        problems += probe.also()
    said = lines[-1] if lines and probe.refusal else f"exit {result.returncode}"
    clean = "refused cleanly" if probe.refusal else "ran cleanly"
    return (clean if not problems else "NOT CLEAN: " + "; ".join(problems)), said
