# dfgat-pairs: build the train / val / test pair lists of a protocol, with ICP-refined ground truth.
#   dfgat-pairs                                       # synthetic data, standard protocol
#   dfgat-pairs data=kitti data.root=/data/kitti protocol=dfgat
#   dfgat-pairs 'splits=[test]'                      # only the test list (e.g. for make demo)
defaults:
  - paths: default
  - hydra: default
  - data: synthetic
  - protocol: standard
  - odometry: auto  # how data=own is posed without a poses file (conf/odometry)
  - _self_
task_name: pairs
num_workers: 2  # ICP processes; both cores of a small machine
overwrite: false
splits: null    # null = every split of the protocol
