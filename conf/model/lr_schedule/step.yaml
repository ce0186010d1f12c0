# @package model.scheduler
# The paper's learning-rate step: 1e-3, then 1e-4 from epoch 15 (experiments move the milestone).
_target_: torch.optim.lr_scheduler.MultiStepLR
_partial_: true
milestones: [15]
gamma: 0.1
