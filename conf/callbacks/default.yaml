model_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: "epoch_{epoch:03d}"
  monitor: ${oc.select:monitor,null}
  mode: max
  save_last: false  # last.ckpt comes from last_checkpoint (Lightning's save_last follows top-k only)
  save_top_k: 1
  auto_insert_metric_name: false
last_checkpoint:  # the true last state, every epoch, at the end and on an interrupt: resume from it
  _target_: dfgat.lit.callbacks.LastCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
learning_rate_monitor:
  _target_: lightning.pytorch.callbacks.LearningRateMonitor
  logging_interval: epoch
model_summary:
  _target_: lightning.pytorch.callbacks.RichModelSummary
  max_depth: 2
progress_bar:
  _target_: lightning.pytorch.callbacks.RichProgressBar
match_pictures:  # Figure-3 picture of the first val pair's matches (the matcher only; no-op for the backbone)
  _target_: dfgat.lit.callbacks.MatchPictureLogger
  every_n_epochs: 5
  max_pairs: 1
