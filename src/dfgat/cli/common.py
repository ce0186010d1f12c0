"""What every entry point shares: where the configs are, and printing the resolved config."""

from __future__ import annotations

import logging
import os
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

log = logging.getLogger("dfgat")


def config_dir() -> str:
    """The Hydra config folder: $DFGAT_CONFIG_DIR, else the repository's conf/ (editable install)."""
    candidates = [os.environ.get("DFGAT_CONFIG_DIR"), Path(__file__).resolve().parents[3] / "conf"]
    for candidate in candidates:
        if candidate and (Path(candidate) / "synth.yaml").is_file():
            return str(Path(candidate).resolve())
    raise FileNotFoundError(
        "dfgat's Hydra configs were not found: install the repository in editable mode "
        "(`make install`, i.e. pip install -e .) or set DFGAT_CONFIG_DIR to its conf/ folder"
    )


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
