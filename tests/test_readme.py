"""The README is the first page of the tool: short, citing nothing outside the repository, and every
command in a runnable fence runs as written.

A fence is runnable when its info string is `bash runnable` (GitHub colours it as bash and shows
nothing more). Each runnable fence runs as one bash script (`-e -o pipefail`) in an empty folder,
where `.venv/bin/` holds the entry points of pyproject.toml's [project.scripts] and `python`, each
started with this test's interpreter: the commands the README user types (`.venv/bin/dfgat-...`
after `make install`) run the code under test, in a checkout's venv or with PYTHONPATH set alike.
Expensive commands (make demo, training) are left unmarked."""

import os
import re
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from helpers.paths import REPO

README = REPO / "README.md"
FENCE = re.compile(r"^```(?P<info>[^\n]*)\n(?P<body>.*?)^```$", re.MULTILINE | re.DOTALL)


def fences(info: str) -> list[str]:
    return [m["body"] for m in FENCE.finditer(README.read_text()) if m["info"].strip() == info]


RUNNABLE = fences("bash runnable")


def test_the_readme_is_short_and_cites_nothing_outside_the_repository():
    text = README.read_text()
    assert len(text.splitlines()) < 300
    for pattern in (r"\bissues? \d", r"#\d+\b", r"REFERENCE\.md", r"JOURNEY\.md", r"\.\./shared"):
        assert not re.search(pattern, text, re.IGNORECASE), pattern
    assert len(RUNNABLE) >= 4


def test_every_config_group_is_listed_in_the_readme():
    text = README.read_text()
    conf = REPO / "conf"
    for folder in sorted({p.parent for p in conf.rglob("*.yaml")} - {conf}):
        group = "experiment" if "experiments" in folder.parts else str(folder.relative_to(conf))
        assert f"| `{group}` |" in text, f"the README's config table lacks the group {group}"
        for option in sorted(p.stem for p in folder.glob("*.yaml")):
            assert f"`{option}`" in text, f"the README does not name {group}={option}"


def _entry_points(bin_dir: Path) -> None:
    """`.venv/bin/<entry point>` and `.venv/bin/python`, started with this interpreter."""
    section = (REPO / "pyproject.toml").read_text().split("[project.scripts]\n", 1)[1].split("\n[", 1)[0]
    scripts = dict(re.findall(r'^([\w-]+) = "([\w.:]+)"$', section, re.MULTILINE))
    assert "dfgat-register" in scripts
    bin_dir.mkdir(parents=True)
    launchers = {"python": f'exec "{sys.executable}" "$@"\n'}
    for name, target in scripts.items():
        module, function = target.split(":")
        code = f'import sys; from {module} import {function}; sys.argv[0] = "{name}"; sys.exit({function}())'
        launchers[name] = f'exec "{sys.executable}" -c \'{code}\' "$@"\n'
    for name, body in launchers.items():
        path = bin_dir / name
        path.write_text("#!/bin/sh\n" + body)
        path.chmod(path.stat().st_mode | stat.S_IXUSR)


@pytest.mark.parametrize("script", RUNNABLE, ids=[s.splitlines()[0][:60] for s in RUNNABLE])
def test_a_runnable_readme_command_runs_as_written(script, tmp_path):
    _entry_points(tmp_path / ".venv" / "bin")
    env = {k: v for k, v in os.environ.items() if k not in ("DFGAT_CONFIG_DIR", "DFGAT_HOME")}
    run = subprocess.run(
        ["bash", "-e", "-o", "pipefail", "-c", script],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, f"{script}\nexit {run.returncode}\n{run.stdout[-3000:]}\n{run.stderr[-3000:]}"
