# @package model.scheduler
# The paper's learning-rate step (step.yaml) moved to epoch 20 of experiment=demo's 30: 1e-3 -> 1e-4 at
# about the same fraction of the run. An option of its own, so that an experiment built on demo with
# another schedule (model/lr_schedule=plateau) inherits no milestones.
defaults:
  - step
  - _self_
milestones: [20]
