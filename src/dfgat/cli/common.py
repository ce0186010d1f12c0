"""What every entry point shares: where the configs are, the usage `--help` prints, and printing the
resolved config."""

from __future__ import annotations

import functools
import logging
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from hydra.core.config_search_path import ConfigSearchPath
from hydra.core.plugins import Plugins
from hydra.plugins.search_path_plugin import SearchPathPlugin
from omegaconf import DictConfig, OmegaConf

import dfgat.conf

log = logging.getLogger("dfgat")
# the configs are the package dfgat.conf (conf/ at the top of the repository, installed with the
# code by setup.py), so a checkout and a wheel find them alike
PACKAGE_CONFIG_DIR = Path(dfgat.conf.__file__).resolve().parent


def config_dir() -> str:
    """The Hydra config folder every command composes from: the configs installed with dfgat."""
    if not (PACKAGE_CONFIG_DIR / "synth.yaml").is_file():
        raise FileNotFoundError(
            f"dfgat's Hydra configs were not found in {PACKAGE_CONFIG_DIR}: reinstall dfgat"
        )
    return str(PACKAGE_CONFIG_DIR)


def user_config_dir() -> Path | None:
    """$DFGAT_CONFIG_DIR: a folder of the user's own configs, searched before the shipped ones (its
    files add options and groups, or replace a shipped file of the same name); None when unset."""
    setting = os.environ.get("DFGAT_CONFIG_DIR")
    if not setting:
        return None
    folder = Path(setting).expanduser().resolve()
    if not folder.is_dir():
        raise FileNotFoundError(f"DFGAT_CONFIG_DIR={setting}: no such folder (a folder of your own configs)")
    return folder


class UserConfigSearchPath(SearchPathPlugin):
    """Puts $DFGAT_CONFIG_DIR on Hydra's search path just before the shipped configs, for every
    command and for Hydra's compose API alike."""

    def manipulate_search_path(self, search_path: ConfigSearchPath) -> None:
        folder = user_config_dir()
        if folder is not None and folder != PACKAGE_CONFIG_DIR:
            search_path.prepend(provider="dfgat-user", path=f"file://{folder}", anchor="main")


# registered by hand (Hydra finds plugins only in its hydra_plugins namespace); every entry point
# imports this module before Hydra builds its search path
Plugins.instance().register(UserConfigSearchPath)


def usage(config_name: str) -> str:
    """The comment lines at the top of a root config, unprefixed: the usage that `--help` prints
    (hydra/default.yaml puts it in `hydra.help.header`)."""
    lines = []
    for line in (Path(config_dir()) / f"{config_name}.yaml").read_text().splitlines():
        if not line.startswith("#"):
            break
        lines.append(line[2:] if line.startswith("# ") else line[1:])
    return "\n".join(lines) + "\n"


OmegaConf.register_new_resolver("dfgat_usage", usage, replace=True)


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


def save_run_info(cfg: DictConfig, output_dir: str | Path) -> None:
    """Record what made this output folder: the resolved config and the git revision."""
    import subprocess

    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    (output_dir / "config.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))
    try:
        revision = subprocess.run(
            ["git", "-C", str(Path(__file__).parent), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        revision = ""
    (output_dir / "git_revision.txt").write_text((revision or "unknown") + "\n")


def user_error_types() -> tuple[type[BaseException], ...]:
    """What a bad input raises (a value, a file, a config entry, a busy folder), as opposed to a bug:
    these reach the user as one line, bugs keep their traceback."""
    from hydra.errors import InstantiationException
    from omegaconf.errors import MissingMandatoryValue

    from dfgat.data.folder_lock import FolderInUseError

    # ValueError covers CheckpointError, KittiFormatError, PairFileError, KeypointCacheError, ...;
    # OSError a missing, unreadable or unwritable file and a full disk
    return (ValueError, OSError, MissingMandatoryValue, InstantiationException, FolderInUseError)


def reports_user_errors(command: str) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Decorator for an entry point's task function: a user error ends the run with exit status 2 and
    one line `<command>: error: <message>` on stderr (Hydra would print a traceback)."""

    def decorate(function: Callable[..., Any]) -> Callable[..., Any]:
        @functools.wraps(function)
        def task(cfg: DictConfig) -> Any:
            try:
                return function(cfg)
            except user_error_types() as error:
                if os.environ.get("HYDRA_FULL_ERROR") == "1":
                    raise
                print(
                    f"{command}: error: {one_line(error)} (HYDRA_FULL_ERROR=1 shows where)", file=sys.stderr
                )
                raise SystemExit(2) from error

        return task

    return decorate


def one_line(error: BaseException) -> str:
    """The message of an error on one line; an OSError without a file name says which call failed."""
    message = " ".join(str(error).split())
    if isinstance(error, OSError) and error.filename is None and error.strerror:
        message = f"{error.strerror} (errno {error.errno}) while writing or reading; {message}"
    return message or type(error).__name__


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
