"""What every entry point shares: where the configs are, the usage `--help` prints, and how a user error
ends a run (one line, exit status 2). What a job does at its start lives in dfgat.workflow.job (the
recipes run the same jobs); it is re-exported here for the entry points."""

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
from dfgat.workflow.job import optional_count, print_config, required_value, save_run_info

__all__ = [
    "config_dir",
    "log",
    "optional_count",
    "print_config",
    "required_value",
    "reports_user_errors",
    "save_run_info",
    "usage",
]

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
