# KISS-ICP odometry only (conf/odometry/auto.yaml holds the settings): scans of a stream, 10-20 Hz.
defaults:
  - auto
  - _self_
method: kiss_icp
