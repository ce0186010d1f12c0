# Registration odometry only (conf/odometry/auto.yaml holds the settings): keyframe drives, scans
# metres and many degrees apart, where KISS-ICP loses track.
defaults:
  - auto
  - _self_
method: registration
