"""read_points: every supported format, and clear errors for bad files."""

import numpy as np
import open3d as o3d
import pytest

from dfgat.data.io import PointCloudError, read_points


@pytest.fixture
def cloud():
    rng = np.random.default_rng(0)
    xyz = rng.uniform(-20, 20, size=(500, 3)).astype(np.float32)
    intensity = rng.uniform(0, 1, size=500).astype(np.float32)
    return xyz, intensity


def test_kitti_bin_roundtrip(tmp_path, cloud):
    xyz, intensity = cloud
    path = tmp_path / "000000.bin"
    np.hstack([xyz, intensity[:, None]]).astype(np.float32).tofile(path)
    loaded = read_points(path)
    assert loaded.xyz.dtype == np.float32 and loaded.xyz.shape == (500, 3)
    np.testing.assert_array_equal(loaded.xyz, xyz)
    np.testing.assert_array_equal(loaded.intensity, intensity)


@pytest.mark.parametrize("suffix", [".pcd", ".ply"])
def test_open3d_formats_with_intensity(tmp_path, cloud, suffix):
    xyz, intensity = cloud
    tensor_cloud = o3d.t.geometry.PointCloud(o3d.core.Tensor(xyz))
    tensor_cloud.point.intensity = o3d.core.Tensor(intensity[:, None])
    path = tmp_path / f"scan{suffix}"
    o3d.t.io.write_point_cloud(filename=str(path), pointcloud=tensor_cloud)
    loaded = read_points(path)
    np.testing.assert_allclose(loaded.xyz, xyz, atol=1e-5)
    np.testing.assert_allclose(loaded.intensity, intensity, atol=1e-5)


def test_legacy_pcd_without_intensity(tmp_path, cloud):
    xyz, _ = cloud
    legacy = o3d.geometry.PointCloud(points=o3d.utility.Vector3dVector(xyz.astype(np.float64)))
    path = tmp_path / "scan.pcd"
    o3d.io.write_point_cloud(filename=str(path), pointcloud=legacy)
    loaded = read_points(path)
    np.testing.assert_allclose(loaded.xyz, xyz, atol=1e-5)
    assert loaded.intensity is None


def test_numpy_and_text_formats(tmp_path, cloud):
    xyz, intensity = cloud
    table = np.hstack([xyz, intensity[:, None]])
    np.save(tmp_path / "a.npy", table)
    np.savez(tmp_path / "b.npz", points=xyz, intensity=intensity)
    np.savetxt(tmp_path / "c.xyz", xyz)
    np.savetxt(tmp_path / "d.txt", table, delimiter=",")
    for name, has_intensity in [("a.npy", True), ("b.npz", True), ("c.xyz", False), ("d.txt", True)]:
        loaded = read_points(tmp_path / name)
        np.testing.assert_allclose(loaded.xyz, xyz, atol=1e-5, err_msg=name)
        assert (loaded.intensity is not None) == has_intensity, name
        if has_intensity:
            np.testing.assert_allclose(loaded.intensity, intensity, atol=1e-5, err_msg=name)


def test_bin_size_not_multiple_of_16(tmp_path):
    path = tmp_path / "broken.bin"
    path.write_bytes(b"\0" * 100)
    with pytest.raises(PointCloudError, match=r"broken\.bin: 100 bytes is not a multiple of 16"):
        read_points(path)


def test_empty_cloud(tmp_path):
    path = tmp_path / "empty.bin"
    path.write_bytes(b"")
    with pytest.raises(PointCloudError, match=r"empty\.bin: the cloud holds 0 valid points.*empty"):
        read_points(path)


def test_too_few_points(tmp_path, cloud):
    np.save(tmp_path / "few.npy", cloud[0][:10])
    with pytest.raises(PointCloudError, match=r"few\.npy: the cloud holds 10 valid points, at least 100"):
        read_points(tmp_path / "few.npy", min_points=100)


def test_unknown_extension(tmp_path):
    path = tmp_path / "scan.las"
    path.write_bytes(b"LASF")
    with pytest.raises(
        PointCloudError, match=r"scan\.las: unknown point cloud extension '\.las'.*\.bin.*\.pcd"
    ):
        read_points(path)


def test_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"nothere\.bin"):
        read_points(tmp_path / "nothere.bin")


def test_wrong_array_shape(tmp_path):
    np.save(tmp_path / "flat.npy", np.zeros(12))
    with pytest.raises(PointCloudError, match=r"flat\.npy: expected an \(N, 3\) or \(N, 4\) array.*\(12,\)"):
        read_points(tmp_path / "flat.npy")


def test_not_a_point_file(tmp_path):
    path = tmp_path / "notes.txt"
    path.write_text("hello world\n")
    with pytest.raises(PointCloudError, match=r"notes\.txt: not a whitespace- or comma-separated table"):
        read_points(path)


def test_nan_and_inf_dropped_with_count(tmp_path, cloud):
    xyz, intensity = cloud
    xyz = xyz.copy()
    xyz[3, 0] = np.nan
    xyz[7, 2] = np.inf
    xyz[9, 1] = -np.inf
    path = tmp_path / "holes.bin"
    np.hstack([xyz, intensity[:, None]]).astype(np.float32).tofile(path)
    with pytest.warns(UserWarning, match=r"holes\.bin: dropped 3 of 500 points with NaN or infinite"):
        loaded = read_points(path)
    assert len(loaded) == 497
    assert np.isfinite(loaded.xyz).all()
    np.testing.assert_array_equal(loaded.intensity, np.delete(intensity, [3, 7, 9]))


def test_all_nan_is_an_empty_cloud(tmp_path):
    np.save(tmp_path / "nan.npy", np.full((5, 3), np.nan, dtype=np.float32))
    with (
        pytest.warns(UserWarning, match="dropped 5 of 5"),
        pytest.raises(PointCloudError, match="0 valid points"),
    ):
        read_points(tmp_path / "nan.npy")


def test_a_coordinate_beyond_the_documented_bound_is_refused_naming_the_point(tmp_path, cloud):
    """3e38 is finite, so the NaN check keeps it; it would overflow every voxel grid downstream."""
    xyz, intensity = cloud
    xyz = xyz.copy()
    xyz[42, 1] = 3e38
    path = tmp_path / "damaged.bin"
    np.hstack([xyz, intensity[:, None]]).astype(np.float32).tofile(path)
    with pytest.raises(
        PointCloudError, match=r"damaged\.bin: point 42 has a coordinate of 3e\+38 m \(1 point"
    ):
        read_points(path)
    xyz[42, 1] = 6.5e6  # a UTM northing: far, but a coordinate a map frame holds
    np.hstack([xyz, intensity[:, None]]).astype(np.float32).tofile(path)
    assert read_points(path).xyz[42, 1] == np.float32(6.5e6)
