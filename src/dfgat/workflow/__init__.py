"""The workflow layer: dfgat's stages as Python functions and the recipes that chain them. It is the
one layer that reads Hydra configs: what it hands below (eval, pipelines, data) are typed settings
or plain mappings.

- job: what every job does at its start (print and record its config, read required settings)
- stages: the data stages: synthesise, build_pairs, extract_keypoints (a composed config in, a summary out)
- evaluation: evaluate_registration, dfgat-eval's stage (the benchmark, its tables printed)
- matcher_metrics: test_matcher, dfgat-test-matcher's stage (Table 1's matching figures of a checkpoint)
- training: the fit-then-test loop of dfgat-train-backbone and dfgat-train
- handover: which checkpoint of a finished training run the next stage takes (best or last)
- keep: a fine-tune's guard: a network is kept only when it beats its start on val by more than chance
- choose: the best of several matcher runs by a val metric, bundled (recipe=campaign)
- drive: dfgat-register --drive (a recording or folder posed, its poses and map written)
- bundling: the recipes' plain bundle and report stages
- recipe: a Hydra-composed chain of stages (conf/recipe/), resumable, refusing changed settings

The entry points in dfgat.cli are thin shells over these functions; `dfgat-recipe` runs a recipe.
"""
