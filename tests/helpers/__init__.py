"""What several test modules share (configs, hand-written KITTI drives, fake keypoint caches, ICP
checks of synthetic poses); importable from any test folder because pytest puts tests/ on the path."""
