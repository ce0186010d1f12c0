# Your own drive: a folder of consecutive scans (any format read_points reads, in name order, an
# optional times.txt) or a recording of one point-cloud topic (timed by its header stamps), with no
# poses. dfgat-pairs imports it into the KITTI layout under `root`, with poses from KISS-ICP odometry
# (pip install kiss-icp) or from your poses file, then builds the pair lists with ICP-refined ground
# truth; every later stage reads `root` like KITTI.
#   dfgat-pairs data=own data.scans=/data/lab_run data.drive=lab protocol=own_drive
#   dfgat-pairs data=own data.scans=/data/lab_run data.drive=lab data.poses=/data/lab_run/poses.txt
#   dfgat-pairs data=own data.scans=/data/lab_run data.drive=lab data.pairs=/data/lab_run/pairs.jsonl
#   dfgat-pairs data=own data.scans=/data/lab_run.mcap data.topic=/ouster/points data.drive=lab
#   dfgat-eval data=own data.drive=lab protocol=own_drive split=all
name: own_${.drive}
drive: my_drive           # a name for the drive: its folder under data/own/ and its pair lists
scans: null               # the folder of scans (or its velodyne/ subfolder), or a recording: a ROS 1
                          # .bag (or a folder of them), a ROS 2 bag folder, an .mcap, an Ouster .pcap
                          # (pip install 'dfgat[recordings]'; Ouster: pip install ouster-sdk)
topic: null               # a recording's sensor_msgs/msg/PointCloud2 topic; null = its only one
meta: null                # an Ouster .pcap's sensor metadata .json; null = the one found beside it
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
