"""What every entry point shares: where the configs are, the usage `--help` prints, and how a user error
ends a run (one line, exit status 2). What a job does at its start lives in dfgat.workflow.job (the
recipes run the same jobs); it is re-exported here for the entry points."""

from __future__ import annotations

import functools
import logging
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from hydra.core.config_search_path import ConfigSearchPath
from hydra.core.plugins import Plugins
from hydra.plugins.search_path_plugin import SearchPathPlugin
from omegaconf import DictConfig, OmegaConf

import dfgat.conf
from dfgat.workflow.job import (
    optional_count,
    print_config,
    required_value,
    save_hydra_record,
    save_run_info,
)

__all__ = [
    "config_dir",
    "log",
    "optional_count",
    "print_config",
    "required_value",
    "reports_hydra_errors",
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


# Hydra prints its own errors (composition, a run folder it cannot write) on several lines with exit
# status 1, unless HYDRA_FULL_ERROR=1, when it raises them: an entry point sets it for Hydra and prints
# the error on one line itself. The mark tells our HYDRA_FULL_ERROR=1 from the user's (who wants the
# traceback), in the processes a run starts (DDP) too.
FULL_ERROR = "HYDRA_FULL_ERROR"
FULL_ERROR_SET_BY_DFGAT = "DFGAT_SET_HYDRA_FULL_ERROR"


def user_wants_tracebacks() -> bool:
    """HYDRA_FULL_ERROR=1 set by the user: every error raised with its traceback."""
    return os.environ.get(FULL_ERROR) == "1" and os.environ.get(FULL_ERROR_SET_BY_DFGAT) != "1"


def reports_user_errors(command: str) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Decorator for an entry point's task function: a user error ends the run with exit status 2 and
    one line `<command>: error: <message>` on stderr (Hydra would print a traceback). A run that was
    not refused gets Hydra's record of it (.hydra/, which Hydra no longer writes before the job), if
    its job has not written it already."""

    def decorate(function: Callable[..., Any]) -> Callable[..., Any]:
        @functools.wraps(function)
        def task(cfg: DictConfig) -> Any:
            try:
                result = function(cfg)
            except user_error_types() as error:
                if user_wants_tracebacks():
                    raise
                print(
                    f"{command}: error: {one_line(error)} (HYDRA_FULL_ERROR=1 shows where)", file=sys.stderr
                )
                raise SystemExit(2) from error
            except BaseException:  # a bug or a kill: the record says what was running
                save_hydra_record(cfg)
                raise
            save_hydra_record(cfg)
            return result

        return task

    return decorate


def reports_hydra_errors(
    command: str, config_name: str
) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Decorator for an entry point's `@hydra.main` function: what Hydra refuses before the job runs
    (a key or group that is not there, an override it cannot parse, a run folder it cannot write) ends
    the run like a user error: one line naming the override and its near matches, exit status 2.
    `--help`, `--cfg`, `-m` sweeps and the user's HYDRA_FULL_ERROR=1 work as with Hydra alone."""

    def decorate(hydra_main: Callable[..., Any]) -> Callable[..., Any]:
        @functools.wraps(hydra_main)
        def main(*args: Any, **kwargs: Any) -> Any:
            if user_wants_tracebacks():
                return hydra_main(*args, **kwargs)
            earlier = {name: os.environ.get(name) for name in (FULL_ERROR, FULL_ERROR_SET_BY_DFGAT)}
            os.environ[FULL_ERROR] = os.environ[FULL_ERROR_SET_BY_DFGAT] = "1"
            try:
                return hydra_main(*args, **kwargs)
            except BrokenPipeError:  # the output's reader has gone (`dfgat-eval --help | head`)
                raise
            except hydra_user_error_types() as error:
                print(f"{command}: error: {hydra_error_message(error, config_name)}", file=sys.stderr)
                raise SystemExit(2) from None
            finally:
                for name, value in earlier.items():
                    if value is None:
                        os.environ.pop(name, None)
                    else:
                        os.environ[name] = value

        return main

    return decorate


def hydra_user_error_types() -> tuple[type[BaseException], ...]:
    """What Hydra raises for a bad command line or run folder (the job's own user errors have ended
    the run already, in `reports_user_errors`)."""
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException
    from yaml import YAMLError  # a config file of DFGAT_CONFIG_DIR that is not YAML (Hydra lets it through)

    return (HydraException, OmegaConfBaseException, OSError, YAMLError)


def hydra_error_message(error: BaseException, config_name: str) -> str:
    """One line for what Hydra refused: the override, what is wrong with it, the near matches."""
    import re

    from hydra.errors import MissingConfigException, OverrideParseException
    from yaml import YAMLError

    if isinstance(error, YAMLError):  # its message names the file, the line and the column
        return f"a config file is not valid YAML: {one_line(error)}"
    if isinstance(error, OverrideParseException):
        return f"{error.override}: not an override Hydra can read ({one_line(error).split(' See ')[0]})"
    if isinstance(error, MissingConfigException) and error.options is not None and error.missing_cfg_file:
        group, _, option = str(error.missing_cfg_file).rpartition("/")
        near = near_matches(option, error.options)
        return (
            f"{group}={option}: no such option in the config group {group}"
            + (f" (did you mean {' or '.join(f'{group}={n}' for n in near)}?)" if near else "")
            + f"; its options: {', '.join(error.options)}"
        )
    text = str(error)
    not_there = re.match(r"Could not override '([^']+)'", text)
    if not_there:
        key = not_there.group(1)
        given = next((a for a in sys.argv[1:] if a.split("=", 1)[0].lstrip("~+") == key), key)
        near = near_matches(key, config_keys(config_name))
        return (
            f"{given}: the {config_name} config has no key or group {key!r}"
            + (f" (did you mean {' or '.join(near)}?)" if near else "")
            + f"; +{key}=... adds one"
        )
    if isinstance(error, OSError):
        # the job's own OSErrors are reported in the job: this one is Hydra's, setting up the run
        return (
            one_line(error) + " (while setting up the run folder: hydra.run.dir, or hydra.sweep.dir with -m)"
        )
    # Hydra's long messages end with where it looked; the first lines say what is wrong
    cause = error.__cause__
    first = " ".join(text.split("\n\n", 1)[0].split())
    return first + (f": {one_line(cause)}" if cause is not None and str(cause) not in text else "")


def near_matches(word: str, candidates: Sequence[str]) -> list[str]:
    """The candidates closest to a mistyped word (at most three, best first)."""
    import difflib

    last = word.rsplit(".", 1)[-1]
    close = difflib.get_close_matches(word, candidates, n=3, cutoff=0.7)
    # a key that exists under another parent (sensor -> data.sensor)
    elsewhere = [c for c in candidates if c.rsplit(".", 1)[-1] == last and c != word]
    return list(dict.fromkeys(close + elsewhere))[:3]


def config_keys(config_name: str) -> list[str]:
    """Every key of a command's composed config, dotted (hydra.* left out), and its config groups."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=config_dir(), version_base="1.3"):
            cfg = compose(config_name=config_name, return_hydra_config=True)
    except Exception:  # the near matches are a courtesy: the error is reported without them
        return []
    finally:
        GlobalHydra.instance().clear()
    keys = list(cfg.hydra.runtime.choices.keys())

    def walk(node: Any, prefix: str) -> None:
        for key in node.keys() if isinstance(node, DictConfig) else ():
            path = f"{prefix}{key}"
            if path == "hydra":
                continue
            keys.append(path)
            walk(node._get_node(key), path + ".")

    walk(cfg, "")
    return list(dict.fromkeys(str(k) for k in keys))


def one_line(error: BaseException) -> str:
    """The message of an error on one line; an OSError without a file name says which call failed."""
    message = " ".join(str(error).split())
    if isinstance(error, OSError) and error.filename is None and error.strerror:
        message = f"{error.strerror} (errno {error.errno}) while writing or reading; {message}"
    return message or type(error).__name__
