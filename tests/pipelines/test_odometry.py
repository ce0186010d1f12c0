"""dfgat.pipelines.odometry: KISS-ICP odometry, and the poser an import takes (its record, its
refusals)."""

from __future__ import annotations

import numpy as np
import pytest

from dfgat.data.io import ScanImportError
from dfgat.data.kitti import KittiOdometry
from dfgat.geometry.se3 import invert
from dfgat.pipelines.odometry import (
    DrivePoser,
    KissIcpSettings,
    OdometryCheck,
    drive_poser,
    kiss_icp_odometry,
)
from dfgat.workflow.stages import shipped_odometry


def test_kiss_icp_odometry_follows_a_synthetic_drive_within_2_percent(synthetic_mini):
    """Sequence 04 of synthetic_mini (22 m in 24 scans). A limit worth knowing: on 6 of the 11 mini
    drives KISS-ICP stalls at its first step (it starts from zero velocity and these drives start at
    5-12 m/s: the first ICP settles near no motion and the constant-velocity model never catches up);
    on the 100-scan drives of data=synthetic_indoor_mix it drifts 0.3-3.9 % (bench note, issue 14)."""
    pytest.importorskip("kiss_icp", reason="pip install kiss-icp (the baselines extra)")
    drive = KittiOdometry(synthetic_mini)[4]
    truth = invert(drive.lidar_poses[0]) @ drive.lidar_poses
    estimate = kiss_icp_odometry([drive.read_scan(f).xyz for f in range(len(drive))], KissIcpSettings())
    length = np.linalg.norm(np.diff(truth[:, :3, 3], axis=0), axis=1).sum()
    assert length > 10.0  # a drive that moves
    drift = np.linalg.norm(estimate[:, :3, 3] - truth[:, :3, 3], axis=1).max()
    assert drift < 0.02 * length, (drift, length)


def test_the_poser_records_what_its_method_reads_and_refuses_an_unknown_method(tmp_path):
    kiss = drive_poser(shipped_odometry("kiss_icp"), tmp_path)
    assert kiss.registration is None and set(kiss.record) == {"method", "kiss_icp"}
    auto = drive_poser(shipped_odometry("auto"), tmp_path)
    assert set(auto.record) == {"method", "kiss_icp", "check", "registration"}
    assert auto.record["registration"]["weights_sha1"] == auto.registration.key["weights_sha1"]
    registration = drive_poser(shipped_odometry("registration"), tmp_path)
    assert "check" not in registration.record and "registration" in registration.record
    with pytest.raises(
        ScanImportError, match=r"odometry.method='slam': expected one of auto, kiss_icp, registration"
    ):
        drive_poser(shipped_odometry("slam"), tmp_path)
    with pytest.raises(ValueError, match="odometry.kiss_icp"):
        drive_poser({**shipped_odometry("kiss_icp"), "kiss_icp": {"max_rnge": 50.0}}, tmp_path)
    # registration odometry without its pipeline is refused by name
    bare = DrivePoser("registration", KissIcpSettings(), OdometryCheck())
    with pytest.raises(ScanImportError, match="registration odometry needs a registration pipeline"):
        bare([np.zeros((10, 3)), np.zeros((10, 3))])


def test_a_bad_registration_setting_is_named_by_where_it_was_given(tmp_path, capsys):
    """The settings class names its field; the config route puts the config key in front of it, and
    dfgat-register --drive names its own flag (no Hydra key for a command-line user)."""
    from dfgat.cli.register import main as register_main

    odometry = shipped_odometry("registration")
    odometry["registration"] = {**odometry["registration"], "skip": 0}
    with pytest.raises(ValueError, match=r"^odometry.registration.skip=0: expected a whole number >= 1"):
        drive_poser(odometry, tmp_path)
    assert register_main(["--drive", str(tmp_path), "--out", str(tmp_path / "out"), "--skip", "0"]) == 2
    error = capsys.readouterr().err
    assert "--skip 0: expected a whole number >= 1" in error and "odometry.registration" not in error
    assert not (tmp_path / "out").exists()
