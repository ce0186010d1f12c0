# The embedded default: procedural scenes scanned by a simulated LiDAR, written in the KITTI
# odometry layout under `root` by `dfgat-synth`; every later stage reads it like real KITTI.
name: synthetic
root: ${paths.data_dir}/synthetic
sequences: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10]
splits:  # KITTI odometry's usual split of its 11 sequences (protocol=dfgat and mdgat bring their papers')
  train: [0, 1, 2, 3, 4, 5]
  val: [6, 7]
  test: [8, 9, 10]
generator:
  seed: 0
  frames_per_sequence: 300
  motion_skew: false  # true: smear each scan by the vehicle's motion during the 0.1 s sweep
  route: random       # random | out_and_back | circuit (drives that come back: loop closures)
  scene: {}
  indoor_sequences: []  # sequences built as indoor storeys (dfgat.data.synthetic.indoor), not streets
  indoor_scene: {}
