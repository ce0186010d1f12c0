"""What every entry point shares: where the configs are, the usage `--help` prints, and printing the
resolved config."""

from __future__ import annotations

import logging
import os
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

log = logging.getLogger("dfgat")
# the configs ship inside the package (package data), so any install finds them
PACKAGE_CONFIG_DIR = Path(__file__).resolve().parents[1] / "conf"


def config_dir() -> str:
    """The Hydra config folder: $DFGAT_CONFIG_DIR when set, else the configs installed with dfgat."""
    candidates = [os.environ.get("DFGAT_CONFIG_DIR"), PACKAGE_CONFIG_DIR]
    for candidate in candidates:
        if candidate and (Path(candidate) / "synth.yaml").is_file():
            return str(Path(candidate).resolve())
    raise FileNotFoundError(
        f"dfgat's Hydra configs were not found in {PACKAGE_CONFIG_DIR}: reinstall dfgat, or set "
        "DFGAT_CONFIG_DIR to a folder of dfgat configs"
    )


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
