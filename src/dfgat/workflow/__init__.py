"""The workflow layer: dfgat's stages as Python functions and the recipes that chain them.

- job: what every job does at its start (print and record its config, read required settings)
- stages: synthesise, build_pairs, extract_keypoints (one composed config in, a summary out)
- training: the fit-then-test loop of dfgat-train-backbone and dfgat-train
- handover: which checkpoint of a finished training run the next stage takes (best or last)
- recipe: a Hydra-composed chain of stages (conf/recipe/), resumable, refusing changed settings

The entry points in dfgat.cli are thin shells over these functions; `dfgat-recipe` runs a recipe.
"""
