# Your own drive: a folder of consecutive scans (any format read_points reads, in name order, an
# optional times.txt) with no poses. dfgat-pairs imports it into the KITTI layout under `root`, with
# poses from KISS-ICP odometry (pip install kiss-icp) or from your poses file, then builds the pair
# lists with ICP-refined ground truth; every later stage reads `root` like KITTI.
#   dfgat-pairs data=own data.scans=/data/lab_run data.drive=lab protocol=own_drive
#   dfgat-pairs data=own data.scans=/data/lab_run data.drive=lab data.poses=/data/lab_run/poses.txt
#   dfgat-pairs data=own data.scans=/data/lab_run data.drive=lab data.pairs=/data/lab_run/pairs.jsonl
#   dfgat-eval data=own data.drive=lab protocol=own_drive split=all
name: own_${.drive}
drive: my_drive           # a name for the drive: its folder under data/own/ and its pair lists
scans: null               # the folder of scans (or its velodyne/ subfolder)
root: ${paths.data_dir}/own/${.drive}
poses: null               # a poses file: KITTI (12 values a line), TUM (8) or 4x4 rows (16); null = odometry
pose_format: auto         # auto | kitti | tum | matrix
pairs: null               # your ground-truth pairs (pairs.jsonl, or rows `i j` + 12/16 values): the pair
                          # lists are these pairs (ICP-refined, split by the protocol's time_split), and
                          # without a poses file no odometry runs
# without a poses file the drive is posed by odometry: conf/odometry (odometry=auto|kiss_icp|registration)
min_points: 100           # a scan with fewer valid points is refused by name
sequences: [0]             # the imported drive is sequence 00 of `root`
splits:                    # one drive in every split (protocol=own_finetune cuts it by time, own_drive
  all: [0]                 # pairs it in one split `all`)
  train: [0]
  val: [0]
  test: [0]
