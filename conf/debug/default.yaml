# @package _global_
# Base of the debug configs: one CPU process, no multi-worker loading, verbose Hydra.
task_name: debug
hydra:
  job_logging:
    root:
      level: DEBUG
trainer:
  max_epochs: 1
  accelerator: cpu
  devices: 1
  detect_anomaly: true
datamodule:
  num_workers: 0
