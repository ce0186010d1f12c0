"""The keypoint cache: contents, resume after a kill, and refusal of stale or foreign entries."""

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch

from dfgat.data.keypoint_cache import KeypointCache, KeypointCacheError
from dfgat.data.kitti import KittiOdometry
from dfgat.data.pairs import Pair, read_pair_list
from dfgat.geometry.se3 import apply, invert
from dfgat.models.backbone import KPConvBackbone
from dfgat.pipelines.training_cache import ExtractionSettings, build_cache
from dfgat.weights import load_backbone
from helpers.configs import CONFIG_DIR

TINY = {"base_channels": 8, "num_levels": 3, "descriptor_dim": 16, "max_neighbors": 24}


def save_tiny_backbone(path, seed: int) -> None:
    torch.manual_seed(seed)
    backbone = KPConvBackbone(**TINY)
    torch.save({"backbone_config": backbone.config, "state_dict": backbone.state_dict()}, path)


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory):
    folder = tmp_path_factory.mktemp("weights")
    save_tiny_backbone(folder / "a.pt", 0)
    save_tiny_backbone(folder / "b.pt", 1)
    return folder / "a.pt", folder / "b.pt"


def two_pairs(root):
    sequence = KittiOdometry(root)[10]
    return {"test": [Pair(10, i + 8, i, 8.0, sequence.relative_transform(i, i + 8)) for i in (0, 4)]}


def test_cache_entries_hold_what_the_encoders_need(synthetic_mini, checkpoints, tmp_path):
    settings = ExtractionSettings(num_keypoints=64, patch_size=8)

    def build() -> dict:
        return build_cache(
            synthetic_mini,
            two_pairs(synthetic_mini),
            load_backbone(checkpoints[0]),
            checkpoints[0],
            tmp_path,
            settings,
            {"test": 2},
            "fp",
            progress=False,
        )

    summary = build()
    assert summary["entries"] == 8 and summary["written"] == 8  # frames 0, 4, 8, 12 at 2 headings
    cache = KeypointCache.open(tmp_path)
    recorded, turned = cache.read(10, 8, 0), cache.read(10, 8, 1)
    for entry in (recorded, turned):
        assert entry.xyz.shape == (64, 3) and entry.scores.shape == (64,)
        assert entry.descriptors.shape == (64, 16)
        np.testing.assert_allclose(np.linalg.norm(entry.descriptors, axis=1), 1.0, atol=1e-4)
        assert entry.fpfh.shape == (64, 33) and np.isfinite(entry.fpfh).all() and entry.fpfh.sum() > 0
        assert entry.patches.shape == (64, 8, 3)
        assert np.linalg.norm(entry.patches, axis=2).max() < 5.0, "patches are local"
        assert entry.global_feature.shape == (32,)
    np.testing.assert_array_equal(recorded.rotation, np.eye(4))
    assert np.degrees(np.arccos(np.clip(turned.rotation[0, 0], -1, 1))) > 1.0
    # the turned entry's keypoints lie on the recorded scan once turned back
    scan = KittiOdometry(synthetic_mini)[10].read_scan(8).xyz
    from scipy.spatial import cKDTree

    back = apply(invert(turned.rotation), turned.xyz.astype(np.float64))
    assert np.median(cKDTree(scan).query(back)[0]) < 0.3
    # a second run is a no-op
    again = build()
    assert again["written"] == 0 and again["reused"] == 8


def test_a_cache_from_another_checkpoint_is_refused(synthetic_mini, checkpoints, tmp_path):
    settings = ExtractionSettings(num_keypoints=32, patch_size=4)
    pairs = {"test": two_pairs(synthetic_mini)["test"][:1]}
    build_cache(
        synthetic_mini,
        pairs,
        load_backbone(checkpoints[0]),
        checkpoints[0],
        tmp_path,
        settings,
        {"test": 1},
        "fp",
        progress=False,
    )
    with pytest.raises(KeypointCacheError, match=r"extracted from checkpoint .*a\.pt.*checkpoint_sha1"):
        build_cache(
            synthetic_mini,
            pairs,
            load_backbone(checkpoints[1]),
            checkpoints[1],
            tmp_path,
            settings,
            {"test": 1},
            "fp",
            progress=False,
        )
    # an entry smuggled in from another cache is caught when read
    other = tmp_path.parent / (tmp_path.name + "_other")
    build_cache(
        synthetic_mini,
        pairs,
        load_backbone(checkpoints[1]),
        checkpoints[1],
        other,
        settings,
        {"test": 1},
        "fp",
        progress=False,
    )
    os.replace(other / "10_000000_h0.npz", tmp_path / "10_000000_h0.npz")
    with pytest.raises(
        KeypointCacheError, match=r"10_000000_h0\.npz: extracted from checkpoint sha1 .* stale entry"
    ):
        KeypointCache.open(tmp_path).read(10, 0, 0)
    (tmp_path / "10_000008_h0.npz").write_bytes(b"not an archive")
    with pytest.raises(KeypointCacheError, match=r"10_000008_h0\.npz: damaged cache entry"):
        KeypointCache.open(tmp_path).read(10, 8, 0)


def test_killed_extraction_resumes(synthetic_mini, checkpoints, tmp_path):
    data = [
        f"data.root={synthetic_mini}",
        "protocol=mdgat",
        f"paths.pairs_dir={tmp_path / 'pairs'}",
        f"hydra.run.dir={tmp_path / 'run'}",
    ]
    env = {**os.environ, "DFGAT_CONFIG_DIR": CONFIG_DIR}
    built = subprocess.run(
        [sys.executable, "-m", "dfgat.cli.pairs", *data, "num_workers=1"],
        env=env,
        capture_output=True,
        text=True,
    )
    assert built.returncode == 0, built.stderr[-2000:]
    command = [
        sys.executable,
        "-m",
        "dfgat.cli.extract",
        *data,
        f"cache_dir={tmp_path / 'cache'}",
        f"ckpt_path={checkpoints[0]}",
        "splits=[test]",
        "headings.test=1",
        "settings.num_keypoints=32",
        "settings.patch_size=4",
    ]
    process = subprocess.Popen(
        command, env=env, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    deadline = time.time() + 180
    while time.time() < deadline and len(list((tmp_path / "cache").glob("*_h0.npz"))) < 3:
        assert process.poll() is None, "extraction ended before it could be killed"
        time.sleep(0.05)
    os.killpg(process.pid, signal.SIGKILL)
    process.wait()
    before = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "cache").glob("*_h0.npz")}
    finished = subprocess.run(command, env=env, capture_output=True, text=True)
    assert finished.returncode == 0, finished.stderr[-2000:]
    after = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "cache").glob("*_h0.npz")}
    frames = {
        f
        for pair in read_pair_list(tmp_path / "pairs" / "test.tsv")
        for f in (pair.ref_frame, pair.src_frame)
    }
    assert set(after) == {f"10_{f:06d}_h0.npz" for f in frames}
    assert all(after[name] == mtime for name, mtime in before.items()), "finished entries were rewritten"
    assert not list((tmp_path / "cache").glob("*.tmp*"))
    assert len(before) < len(after)
