# @package model.scheduler
# No fixed length: the learning rate divided by 3 when the monitored val metric (model.scheduler_monitor,
# val/f1 by default) has not risen for `patience` validations; with an EarlyStopping callback the run
# ends when it stops rising for good. Needs a validation every epoch.
_target_: torch.optim.lr_scheduler.ReduceLROnPlateau
_partial_: true
mode: max
factor: 0.3333
patience: 2
