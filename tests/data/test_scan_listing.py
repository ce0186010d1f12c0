"""A folder of the user's scans: the point cloud files in natural name order (side files left out),
their times from times.txt or 0.1 s apart, and a clear refusal of a folder that is not a drive."""

from __future__ import annotations

import numpy as np
import open3d as o3d
import pytest

from dfgat.data.io import ScanImportError
from dfgat.data.scan_listing import list_scans, read_timestamps


def test_scans_are_listed_in_natural_order_whatever_their_format(tmp_path):
    rng = np.random.default_rng(0)
    for k in range(1, 12):
        xyz = rng.uniform(-5, 5, (50, 3)).astype(np.float32)
        name = tmp_path / f"scan_{k}"
        if k % 3 == 0:
            np.concatenate([xyz, np.zeros((50, 1), np.float32)], axis=1).tofile(name.with_suffix(".bin"))
        elif k % 3 == 1:
            np.save(name.with_suffix(".npy"), xyz)
        else:
            cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz.astype(np.float64)))
            o3d.io.write_point_cloud(str(name.with_suffix(".pcd")), cloud)
    for side in ("times.txt", "calib.txt", "poses_kitti.txt", "pairs.txt", "timestamps.txt"):
        (tmp_path / side).write_text("0\n")  # .txt is a point cloud format too: these are not scans
    scans = list_scans(tmp_path)
    assert [p.stem for p in scans] == [f"scan_{k}" for k in range(1, 12)]  # 2 before 10
    assert {p.suffix for p in scans} == {".bin", ".npy", ".pcd"}
    (tmp_path / "velodyne").mkdir()
    for k in (10, 9):
        np.save(tmp_path / "velodyne" / f"{k:06d}.npy", np.zeros((5, 3), np.float32))
    assert [p.name for p in list_scans(tmp_path)] == ["000009.npy", "000010.npy"]  # velodyne/ first


def test_times_come_from_times_txt_or_ten_hertz_and_bad_folders_are_refused(tmp_path):
    np.testing.assert_allclose(read_timestamps(tmp_path, 3), [0.0, 0.1, 0.2])  # no times.txt: 10 Hz
    (tmp_path / "times.txt").write_text("0.0\n0.25\n0.5\n")
    np.testing.assert_allclose(read_timestamps(tmp_path, 3), [0.0, 0.25, 0.5])
    (tmp_path / "times.txt").write_text("0.0\n0.1\n")
    with pytest.raises(ScanImportError, match=r"times.txt: 2 timestamps for 3 scans"):
        read_timestamps(tmp_path, 3)
    (tmp_path / "times.txt").write_text("0.0\n0.2\n0.1\n")
    with pytest.raises(ScanImportError, match="must be finite and increase"):
        read_timestamps(tmp_path, 3)
    (tmp_path / "times.txt").write_text("0.0\nsoon\n0.2\n")
    with pytest.raises(ScanImportError, match="expected one timestamp"):
        read_timestamps(tmp_path, 3)
    with pytest.raises(ScanImportError, match="0 point cloud file"):
        list_scans(tmp_path)  # times.txt alone: no scans
    with pytest.raises(ScanImportError, match="no such folder"):
        list_scans(tmp_path / "nowhere")
