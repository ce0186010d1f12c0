# Offline by default: most clusters have no internet. Upload later with `wandb sync <run>/wandb/offline-run-*`,
# or log live with logger.wandb.offline=false once `wandb login` has been run.
wandb:
  _target_: lightning.pytorch.loggers.wandb.WandbLogger
  save_dir: ${paths.output_dir}
  offline: true
  project: dfgat
  name: ${task_name}
  group: ""
  tags: ${oc.select:tags,[]}
  log_model: false
  prefix: ""
