# @package hydra.launcher
# A sweep submitted to SLURM by hydra-submitit-launcher (pip install -e '.[sweeps]'), one job per
# sweep point, as a job array. Every key of the plugin's `submitit_slurm` config can be set the same
# way (qos, account, constraint, additional_parameters, setup, ...).
#   dfgat-train -m experiment=ablation_loss trainer=gpu hydra/launcher=slurm hydra.launcher.partition=gpu
#   dfgat-train -m experiment=ablation_encoder trainer=ddp trainer.devices=4 hydra/launcher=slurm \
#       hydra.launcher.partition=gpu hydra.launcher.timeout_min=720 hydra.launcher.mem_gb=128
# One task per device (what Lightning's SLURM environment expects) and one GPU per device: on a
# CPU-only partition add hydra.launcher.gpus_per_node=null. Logs of each job: ${hydra.sweep.dir}/.submitit/.
defaults:
  - submitit_slurm
  - _self_

partition: null          # null: the cluster's default partition
timeout_min: 240         # wall-clock limit of each job, minutes
mem_gb: 32               # memory per node, GB
cpus_per_task: 8         # the data loader's workers (datamodule.num_workers) plus the main process
gpus_per_node: ${trainer.devices}
tasks_per_node: ${trainer.devices}
nodes: ${oc.select:trainer.num_nodes,1}
array_parallelism: 8     # at most this many sweep jobs run at the same time
