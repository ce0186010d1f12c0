"""dfgat: learned LiDAR point cloud registration (DFGAT) in pure PyTorch."""

__version__ = "0.1.0"
