# The shared real validation drives (../shared/data/real/dev beside the checkout: HDL-64E road and
# city, a 64-ring indoor sensor), for model selection and reporting; never for training.
#   dfgat-eval data=real_dev robustness=true
#   dfgat-eval data=real_dev data.max_pairs_per_set=20 methods=[fpfh_ransac,dfgat]
defaults:
  - folder
  - _self_
name: real_dev
root: ${paths.root_dir}/../shared/data/real/dev
