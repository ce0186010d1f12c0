# dfgat-recipe: a chain of dfgat stages (synthesise, pairs, train, extract, bundle, evaluate, report)
# run as one resumable command; each stage is the job its own entry point runs.
#   dfgat-recipe                                  # recipe=demo: what `make demo` runs
#   dfgat-recipe recipe=demo_train                # the demo with both networks trained from scratch
#   dfgat-recipe recipe=matcher backbone=src/dfgat/weights/dfgat_synthetic.pt   # a matcher on a backbone
#   dfgat-recipe recipe=shipped_weights           # the shipped bundle from scratch (about 2 h 15 min, 2 cores)
#   dfgat-recipe recipe=finetune data.scans=DIR data.drive=NAME   # fine-tune on your own drive
#   dfgat-recipe recipe=demo_train trainer=gpu    # every training on the GPU, extraction and evaluation on cuda
#   dfgat-recipe recipe=finetune --dry-run ...    # print each step's command, run nothing
# A killed recipe is started again with the same command: finished steps are skipped, a training
# resumes from its last.ckpt. A step folder made with other settings is refused (another runs=).
# The recipes: conf/recipe/*.yaml (each names its steps; recipe.steps.<step>=null drops one).
defaults:
  - _self_
  - recipe: demo
  - trainer: cpu    # cpu | gpu | ...: the conf/trainer option of every training step

device: null        # extraction and evaluation: null = cpu with trainer=cpu, else cuda
torch_threads: 1    # torch's threads in extraction and evaluation (2-core machine: 1)
common: []          # the recipe's own overrides of every step (before the step's)
overrides: []       # yours, for every step, e.g. "overrides=['paths.data_dir=/scratch/data']"
