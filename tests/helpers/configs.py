"""The shipped Hydra configs, composed the way each command composes them."""

from hydra import compose, initialize_config_dir

import dfgat.cli.common  # noqa: F401  (registers the resolver of hydra.help, as every command does)
from helpers.paths import REPO

CONFIG_DIR = str(REPO / "conf")


def compose_config(config_name: str, overrides: list[str] | None = None):
    """One root config (`train`, `eval`, ...) with `overrides`, its Hydra node included."""
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        return compose(config_name=config_name, overrides=overrides or [], return_hydra_config=True)
