# Several GPUs on one node (trainer.devices=4), or several nodes through SLURM (trainer.num_nodes).
# On a CPU-only machine, `trainer=ddp trainer.accelerator=cpu trainer.devices=2` runs two gloo processes.
defaults:
  - default
strategy: ddp
accelerator: gpu
devices: 4
num_nodes: 1
sync_batchnorm: true
precision: bf16-mixed
