"""The experiments of each command, one search-path package per command (train/, train_backbone/)."""
