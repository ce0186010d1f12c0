"""What every dfgat job does at its start, whichever entry point or recipe runs it: print the resolved
config, record what made its run folder, read the count and path settings it cannot run without."""

from __future__ import annotations

import logging
import os
import re
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

log = logging.getLogger("dfgat")

# `${oc.env:NAME}` is how a config reads a secret (an API key, a token, a password): the records a
# run writes (config.yaml, .hydra/, a recipe's .recipe/) show the interpolation, never the value. A
# value shorter than this is not hidden (a short value would be replaced all over the record), nor
# dfgat's own folders (DFGAT_HOME, DFGAT_CONFIG_DIR, which the records must name): any other
# variable, DFGAT_WANDB_KEY included, is a secret.
ENV_INTERPOLATION = re.compile(r"\$\{oc\.env:([A-Za-z_][A-Za-z0-9_]*)")
MIN_SECRET_LENGTH = 6
DFGAT_FOLDERS = ("DFGAT_HOME", "DFGAT_CONFIG_DIR")


# the secrets a caller in this process read for the jobs it runs: a recipe resolves its steps'
# overrides, so a job's own config holds the value and no longer the interpolation that read it
_HANDED_DOWN: dict[str, str] = {}


@contextmanager
def secrets_handed_down(secrets: dict[str, str]) -> Iterator[None]:
    """Within: every record a job writes keeps these {value: NAME} out, as its own."""
    earlier = dict(_HANDED_DOWN)
    _HANDED_DOWN.update(secrets)
    try:
        yield
    finally:
        _HANDED_DOWN.clear()
        _HANDED_DOWN.update(earlier)


def env_secrets(*configs: Any) -> dict[str, str]:
    """{value: NAME} of the environment variables that the configs read by `${oc.env:NAME}`, and
    those handed down by the caller (`secrets_handed_down`)."""
    names: set[str] = set()
    for cfg in configs:
        if cfg is not None:
            names.update(ENV_INTERPOLATION.findall(OmegaConf.to_yaml(cfg, resolve=False)))
    return {
        **_HANDED_DOWN,
        **{
            os.environ[n]: n
            for n in sorted(names)
            if n not in DFGAT_FOLDERS and len(os.environ.get(n, "")) >= MIN_SECRET_LENGTH
        },
    }


def without_secrets(text: str, secrets: dict[str, str]) -> str:
    """`text` with each secret value written back as the interpolation that read it."""
    for value in sorted(secrets, key=len, reverse=True):
        text = text.replace(value, "${oc.env:" + secrets[value] + "}")
    return text


def print_config(cfg: DictConfig, keys: tuple[str, ...] | None = None) -> None:
    """Print the resolved config tree (or the named top-level keys) with rich."""
    from rich import print as rich_print
    from rich.tree import Tree

    tree = Tree("config", guide_style="dim")
    for key in keys or tuple(cfg.keys()):
        if key in cfg:
            value = cfg[key]
            text = OmegaConf.to_yaml(value, resolve=True) if isinstance(value, DictConfig) else str(value)
            tree.add(f"[bold]{key}[/bold]").add(text.rstrip())
    rich_print(tree)


def save_hydra_record(cfg: DictConfig) -> None:
    """What Hydra itself would have written into `<run folder>/.hydra/` (config.yaml, hydra.yaml,
    overrides.yaml), written by the job once its checks have passed: conf/hydra/default.yaml turns
    Hydra's own writing off (`output_subdir: null`), which happens before the job runs, so that a
    refused run leaves an earlier run's record, and dfgat-report's labels, as they were. Nothing
    outside a Hydra job."""
    from hydra.core.hydra_config import HydraConfig

    from dfgat.files.atomic import atomic_write_text

    if not HydraConfig.initialized() or _is_secondary_rank():
        return
    hydra_cfg = HydraConfig.get()
    output_dir = OmegaConf.select(hydra_cfg, "runtime.output_dir", default=None, throw_on_missing=False)
    if not output_dir:  # a Hydra config set up by a caller (compose, a test) without a run folder
        return
    task_cfg = OmegaConf.masked_copy(cfg, [key for key in cfg if key != "hydra"])
    record = Path(output_dir) / HYDRA_RECORD
    record.mkdir(parents=True, exist_ok=True)
    secrets = env_secrets(task_cfg, hydra_cfg)
    for name, content in (
        ("config.yaml", task_cfg),
        ("hydra.yaml", {"hydra": hydra_cfg}),
        ("overrides.yaml", hydra_cfg.overrides.task),
    ):
        atomic_write_text(record / name, without_secrets(OmegaConf.to_yaml(content), secrets))


def _is_secondary_rank() -> bool:
    """True in the processes a multi-process run starts beside the first (Lightning's DDP launcher
    re-runs the Hydra job in each, with RANK/LOCAL_RANK set): the run's record is the first's."""
    return any(os.environ.get(name, "0") != "0" for name in ("RANK", "LOCAL_RANK"))


# the folder of a run that holds Hydra's record of it (Hydra's own default name)
HYDRA_RECORD = ".hydra"


def save_run_info(cfg: DictConfig, output_dir: str | Path) -> None:
    """Record what made this output folder: the resolved config, the git revision and Hydra's record
    of the run (`save_hydra_record`). Called once the job's checks have passed."""
    import subprocess

    from dfgat.files.atomic import atomic_write_text

    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    save_hydra_record(cfg)
    resolved = OmegaConf.to_yaml(cfg, resolve=True)
    atomic_write_text(output_dir / "config.yaml", without_secrets(resolved, env_secrets(cfg)))
    try:
        revision = subprocess.run(
            ["git", "-C", str(Path(__file__).parent), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        revision = ""
    atomic_write_text(output_dir / "git_revision.txt", (revision or "unknown") + "\n")


def optional_count(cfg: DictConfig, key: str) -> int | None:
    """cfg[key] as a positive whole number, or None when it is null or 0; anything else is refused by
    name before any work is done (e.g. `num_pairs=abc`)."""
    value = OmegaConf.select(cfg, key, throw_on_missing=True)
    if value is None or value == 0:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ValueError(f"{key}={value!r}: expected a positive whole number or null")
    return int(value)


def required_value(cfg: DictConfig, key: str, hint: str) -> Any:
    """cfg[key], or a ValueError saying how to give it when it is unset (`???` or null)."""
    value = OmegaConf.select(cfg, key, default=None, throw_on_missing=False)
    if value is None or OmegaConf.is_missing(cfg, key):
        raise ValueError(f"{key} is not set: {hint}")
    return value
