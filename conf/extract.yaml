# dfgat-extract: the per-frame keypoint cache the matcher trains on, from a trained backbone.
#   dfgat-extract ckpt_path=logs/train_backbone/runs/<run>/checkpoints/last.ckpt
#   dfgat-extract ckpt_path=... data=kitti data.root=/data/kitti protocol=dfgat
defaults:
  - _self_
  - paths: default
  - hydra: default
  - data: synthetic
  - protocol: standard

task_name: extract
ckpt_path: ???          # a BackboneModule checkpoint or a shipped weights file
backbone: null          # the backbone's config, only for checkpoints that do not record it
cache_dir: ${paths.data_dir}/cache/${data.name}/${protocol.name}/${cache_name}
cache_name: default
splits: [train, val, test]
headings:               # scans per frame: heading 0 as recorded, the others turned about the sensor
  train: 4
  val: 2
  test: 2
settings:
  num_keypoints: 256    # the paper's K
  keypoint_radius: 0.9  # non-maximum suppression radius of equation 1 (3 voxels)
  patch_size: 32        # raw neighbours per keypoint for the PointNet encoder
  yaw_range_deg: 180.0
  roll_pitch_range_deg: 2.0
  seed: 0
overwrite: false
device: cpu
torch_threads: null
