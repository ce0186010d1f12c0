"""Hydra config search-path package: this command's experiments (conf/experiments/train/experiment/)."""
