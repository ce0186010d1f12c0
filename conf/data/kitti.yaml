# Real KITTI odometry: data.root=/path/to/dataset holding sequences/XX/velodyne and poses/XX.txt.
name: kitti
root: ???
sequences: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10]
splits:  # the usual split of the 11 sequences (protocol=dfgat and mdgat bring their papers')
  train: [0, 1, 2, 3, 4, 5]
  val: [6, 7]
  test: [8, 9, 10]
