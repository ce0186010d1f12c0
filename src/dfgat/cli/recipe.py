"""dfgat-recipe: run a recipe (conf/recipe/<name>.yaml), a resumable chain of dfgat stages."""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence
from pathlib import Path

from dfgat.cli.common import (
    config_dir,
    hydra_error_message,
    hydra_user_error_types,
    one_line,
    usage,
    user_error_types,
)


def recipe_names() -> list[str]:
    return sorted(path.stem for path in (Path(config_dir()) / "recipe").glob("*.yaml"))


def compose_recipe(overrides: list[str]):
    """The recipe config of `overrides` (recipe=<name> and its settings), composed by Hydra."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=config_dir(), version_base="1.3", job_name="recipe"):
        return compose(config_name="recipe", overrides=overrides, return_hydra_config=True)


def main(argv: Sequence[str] | None = None) -> int:
    from yaml import YAMLError

    from dfgat.workflow.recipe import run_recipe

    args = list(sys.argv[1:] if argv is None else argv)
    if {"-h", "--help"} & set(args):
        print(usage("recipe") + "\nrecipes: " + ", ".join(recipe_names()))
        return 0
    dry_run = "--dry-run" in args
    overrides = [arg for arg in args if arg != "--dry-run"]
    try:
        recipe = compose_recipe(overrides)
        run_recipe(recipe, config_dir(), dry_run=dry_run)
    except (*user_error_types(), *hydra_user_error_types()) as error:
        if os.environ.get("HYDRA_FULL_ERROR") == "1":
            raise
        # a recipe (or a config one of its steps composes) in DFGAT_CONFIG_DIR that is not YAML
        said = hydra_error_message(error, "recipe") if isinstance(error, YAMLError) else one_line(error)
        print(f"dfgat-recipe: error: {said} (HYDRA_FULL_ERROR=1 shows where)", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
