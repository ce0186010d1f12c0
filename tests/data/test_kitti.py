"""The KITTI odometry reader: files, the pose convention W_i = P_i Tr, T_ij, and bad input."""

import shutil

import numpy as np
import pytest

from dfgat.data.io import PointCloudError, read_points
from dfgat.data.kitti import KittiFormatError, KittiOdometry, KittiSequence
from dfgat.geometry.se3 import apply, invert
from helpers.kitti_layout import TR, straight_drive, write_sequence
from helpers.paths import SHARED_REAL

REAL_SCANS = SHARED_REAL / "hdl64"


@pytest.fixture
def world_points():
    return np.random.default_rng(1).uniform([-50, -50, -2], [80, 80, 10], size=(20000, 3))


@pytest.fixture
def dataset(tmp_path, world_points):
    write_sequence(tmp_path, 3, world_points, straight_drive(6, step=1.5))
    return tmp_path


def test_reads_scans_calibration_times_and_poses(dataset):
    sequence = KittiOdometry(dataset)[3]
    assert len(sequence) == 6 and sequence.has_poses
    np.testing.assert_allclose(sequence.velodyne_to_cam0, TR, atol=1e-12)
    np.testing.assert_allclose(sequence.times, 0.1 * np.arange(6), atol=1e-9)
    np.testing.assert_allclose(sequence.cam0_poses[0], np.eye(4), atol=1e-12)
    assert sequence.read_scan(2).xyz.dtype == np.float32


def test_lidar_poses_and_relative_transform(dataset):
    lidar_poses = straight_drive(6, step=1.5)
    sequence = KittiOdometry(dataset)[3]
    # W_i = P_i Tr is the LiDAR pose relative to LiDAR frame 0, expressed in cam0 of frame 0
    for i in range(6):
        expected = TR @ invert(lidar_poses[0]) @ lidar_poses[i]
        np.testing.assert_allclose(sequence.lidar_poses[i], expected, atol=1e-9)
    for i, j in [(0, 5), (4, 1), (2, 2)]:
        np.testing.assert_allclose(
            sequence.relative_transform(i, j), invert(lidar_poses[i]) @ lidar_poses[j], atol=1e-9
        )
    # distances between LiDAR centres survive the change of frame
    np.testing.assert_allclose(
        np.linalg.norm(sequence.positions()[5] - sequence.positions()[0]),
        np.linalg.norm(lidar_poses[5][:3, 3] - lidar_poses[0][:3, 3]),
        atol=1e-9,
    )


def test_relative_transform_maps_scan_j_onto_scan_i(dataset, world_points):
    sequence = KittiOdometry(dataset)[3]
    scan_i, scan_j = sequence.read_scan(1).xyz, sequence.read_scan(4).xyz
    mapped = apply(sequence.relative_transform(1, 4), scan_j.astype(np.float64))
    from scipy.spatial import cKDTree

    distances, _ = cKDTree(scan_i).query(mapped, k=1)
    # the scans see the same world points, so mapped points land on points of scan i
    assert np.median(distances) < 1e-4


def test_sequence_without_poses_still_reads_scans(dataset):
    shutil.move(dataset / "poses" / "03.txt", dataset / "elsewhere.txt")
    sequence = KittiOdometry(dataset)[3]
    assert not sequence.has_poses and len(sequence.read_scan(0)) > 0
    with pytest.raises(KittiFormatError, match=r"03\.txt: no poses for sequence 03"):
        sequence.lidar_poses  # noqa: B018


def test_missing_dataset_folder(tmp_path):
    with pytest.raises(KittiFormatError, match=rf"{tmp_path / 'nowhere'}: not a KITTI odometry root"):
        KittiOdometry(tmp_path / "nowhere")


def test_missing_sequence(dataset):
    with pytest.raises(KittiFormatError, match=r"sequence 07 is missing \(found \[3\]\)"):
        KittiOdometry(dataset)[7]


def test_missing_velodyne_folder(dataset):
    shutil.rmtree(dataset / "sequences" / "03" / "velodyne")
    with pytest.raises(KittiFormatError, match=r"03/velodyne: sequence 03 has no velodyne folder"):
        KittiOdometry(dataset)[3]


def test_missing_calibration(dataset):
    (dataset / "sequences" / "03" / "calib.txt").unlink()
    with pytest.raises(KittiFormatError, match=r"calib\.txt: calibration file not found"):
        KittiOdometry(dataset)[3].lidar_poses  # noqa: B018


def test_calibration_without_tr(dataset):
    path = dataset / "sequences" / "03" / "calib.txt"
    path.write_text("\n".join(line for line in path.read_text().splitlines() if not line.startswith("Tr")))
    with pytest.raises(KittiFormatError, match=r"calib\.txt: no `Tr:` line"):
        KittiOdometry(dataset)[3].velodyne_to_cam0  # noqa: B018


def test_pose_row_with_wrong_number_of_values_names_the_line(dataset):
    path = dataset / "poses" / "03.txt"
    lines = path.read_text().splitlines()
    lines[3] = " ".join(lines[3].split()[:11])
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(KittiFormatError, match=r"03\.txt:4: pose row has 11 values, 12 expected"):
        KittiOdometry(dataset)[3].cam0_poses  # noqa: B018


def test_pose_count_must_match_scans(dataset):
    path = dataset / "poses" / "03.txt"
    path.write_text("\n".join(path.read_text().splitlines()[:4]) + "\n")
    with pytest.raises(KittiFormatError, match=r"03\.txt: 4 poses for 6 scans"):
        KittiOdometry(dataset)[3].cam0_poses  # noqa: B018


def test_corrupt_scan_in_sequence(dataset):
    (dataset / "sequences" / "03" / "velodyne" / "000002.bin").write_bytes(b"\0" * 17)
    with pytest.raises(PointCloudError, match=r"000002\.bin: 17 bytes is not a multiple of 16"):
        KittiOdometry(dataset)[3].read_scan(2)


@pytest.mark.skipif(not REAL_SCANS.is_dir(), reason=f"real scans not found at {REAL_SCANS}")
def test_real_hdl64_scans_load_through_both_readers():
    sequence = KittiSequence(REAL_SCANS)
    assert len(sequence) == 3 and not sequence.has_poses
    for frame, path in enumerate(sorted((REAL_SCANS / "velodyne").glob("*.bin"))):
        direct, through_sequence = read_points(path), sequence.read_scan(frame)
        np.testing.assert_array_equal(direct.xyz, through_sequence.xyz)
        assert 100_000 < len(direct) < 140_000, len(direct)
        assert direct.intensity is not None and 0.0 <= direct.intensity.min() <= direct.intensity.max() <= 1.0
        # a real HDL-64E on a car: points all around the sensor, the road about 1.73 m below it
        assert np.percentile(direct.xyz[:, 2], 5) == pytest.approx(-1.73, abs=0.6)
        assert np.ptp(direct.xyz[:, 0]) > 60 and np.ptp(direct.xyz[:, 1]) > 60
