# Run folders: logs/<task>/runs/<date>_<time>; sweeps: logs/<task>/multirun/<date>_<time>/<job number>.
run:
  dir: ${paths.log_dir}/${task_name}/runs/${now:%Y-%m-%d}_${now:%H-%M-%S}
sweep:
  dir: ${paths.log_dir}/${task_name}/multirun/${now:%Y-%m-%d}_${now:%H-%M-%S}
  subdir: ${hydra.job.num}
job:
  chdir: false
# Hydra would write .hydra/ (config, overrides) into the run folder before the job starts, over an
# earlier run's record even when the job then refuses the folder: the job writes it itself once its
# checks have passed (dfgat.workflow.job.save_hydra_record)
output_subdir: null
# --help: the usage comments at the top of the root config, then its groups and the composed config
help:
  header: ${dfgat_usage:${hydra.job.config_name}}
job_logging:
  handlers:
    file:
      filename: ${hydra.runtime.output_dir}/${task_name}.log
      delay: true  # opened at the first message: a run refused before it logs anything leaves no trace
