"""Hydra config search-path package: this command's experiments (conf/experiments/train_backbone/experiment/)."""
