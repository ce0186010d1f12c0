"""Pair protocols: the distance rules, ICP-refined ground truth, reuse, resume and foreign lists."""

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from omegaconf import OmegaConf

from dfgat.data.kitti import KittiOdometry
from dfgat.data.pairs import (
    PairListError,
    PairProtocol,
    build_pair_lists,
    pair_list_path,
    read_pair_list,
    select_frame_pairs,
    select_overlap_pairs,
    shared_voxel_share,
    world_voxel_keys,
)
from dfgat.geometry.registration import icp
from dfgat.geometry.se3 import make_transform, rotation_about_axes
from dfgat.metrics.registration import transform_errors
from helpers.configs import CONFIG_DIR, compose_config
from helpers.kitti_layout import write_sequence
from helpers.synthetic import generate_config_drive


def protocol_config(name: str, **overrides) -> PairProtocol:
    config = OmegaConf.to_container(compose_config("pairs", [f"protocol={name}"]).protocol, resolve=True)
    config.update(overrides)
    return PairProtocol.from_config(config)


def drive_positions(num_frames: int, seed: int = 0) -> np.ndarray:
    """(F, 3) positions of a car that speeds up, stops and goes again (0-2 m a frame)."""
    steps = np.abs(np.random.default_rng(seed).normal(1.0, 0.6, size=num_frames))
    steps[40:55] = 0.0
    return np.stack([np.cumsum(steps), np.zeros(num_frames), np.zeros(num_frames)], axis=1)


def test_standard_rule_last_frame_within_10m_and_hop():
    positions = drive_positions(300)
    protocol = protocol_config("standard")
    pairs = select_frame_pairs(positions, protocol, sequence=0)
    assert len(pairs) > 10
    previous_src = -1
    for ref, src, distance in pairs:
        assert ref > previous_src, "the standard rule hops past the previous partner"
        assert distance == pytest.approx(np.linalg.norm(positions[src] - positions[ref]))
        assert distance <= 10.0
        # the next frame is the first one more than 10 m away
        assert np.linalg.norm(positions[src + 1] - positions[ref]) > 10.0
        assert np.all(np.linalg.norm(positions[ref + 1 : src + 1] - positions[ref], axis=1) <= 10.0)
        previous_src = src


def test_exclusion_list_drops_a_pair():
    positions = drive_positions(300)
    protocol = protocol_config("standard")
    ref, src, _ = select_frame_pairs(positions, protocol, sequence=8)[2]
    excluded = protocol_config("standard", exclude=[[8, ref, src]])
    assert (ref, src) not in {(r, s) for r, s, _ in select_frame_pairs(positions, excluded, sequence=8)}


def test_dfgat_and_mdgat_rules():
    positions = drive_positions(300)
    for ref, src, distance in select_frame_pairs(positions, protocol_config("dfgat"), sequence=0):
        assert distance >= 10.0
        assert np.all(np.linalg.norm(positions[ref + 1 : src] - positions[ref], axis=1) < 10.0)
    mdgat = select_frame_pairs(positions, protocol_config("mdgat"), sequence=0)
    assert len(mdgat) > 200
    assert all(0.0 <= d <= 11.0 for _, _, d in mdgat)
    assert mdgat == select_frame_pairs(positions, protocol_config("mdgat"), sequence=0), "seeded"


def test_dense_rule_gives_every_frame_a_near_and_a_far_partner():
    positions = drive_positions(300)
    dense = protocol_config("dense")
    pairs = select_frame_pairs(positions, dense, sequence=0)
    by_frame: dict[int, list[float]] = {}
    for ref, src, distance in pairs:
        assert src > ref
        by_frame.setdefault(ref, []).append(distance)
    assert len(pairs) == len({(r, s) for r, s, _ in pairs}), "no pair twice"
    # every frame with a frame 5-30 m ahead has a partner in each band (two, unless one draw served both)
    for ref in range(250):
        ahead = np.linalg.norm(positions[ref + 1 : ref + 101] - positions[ref], axis=1)
        if not ((ahead >= 5.0) & (ahead <= 30.0)).any():
            continue
        distances = by_frame[ref]
        assert any(d <= 11.0 for d in distances) and any(5.0 <= d <= 30.0 for d in distances)
    assert sum(len(v) == 2 for v in by_frame.values()) > 200
    # the first band alone is MDGAT's rule, drawn the same way: the earlier protocols keep their
    # pairs and their fingerprints (extra_bands is hashed only when set)
    near_only = protocol_config("dense", extra_bands=[])
    assert all(0.0 <= d <= 11.0 for _, _, d in select_frame_pairs(positions, near_only, sequence=0))
    assert "extra_bands" not in protocol_config("mdgat").to_dict()
    assert (
        protocol_config("mdgat").fingerprint
        != protocol_config("mdgat", extra_bands=[[5, 30]], hop=False).fingerprint
    )
    with pytest.raises(ValueError, match=r"extra_bands need partner 'random_within'"):
        protocol_config("standard", extra_bands=[[5.0, 30.0]])
    with pytest.raises(ValueError, match=r"extra band \[30.0, 5.0\]"):
        protocol_config("dense", extra_bands=[[30.0, 5.0]])


def test_protocol_config_typo_is_named():
    config = OmegaConf.to_container(compose_config("pairs").protocol, resolve=True)
    config["min_distnace"] = 5.0
    with pytest.raises(ValueError, match=r"unknown settings \['min_distnace'\]"):
        PairProtocol.from_config(config)


def test_icp_recovers_a_perturbed_ground_truth(synthetic_mini):
    sequence = KittiOdometry(synthetic_mini)[0]
    ref_xyz, src_xyz = sequence.read_scan(0).xyz, sequence.read_scan(8).xyz
    truth = sequence.relative_transform(0, 8)
    # the synthetic poses are exact: perturb them by 0.3 m and 1 degree and let ICP find them again
    direction = np.array([0.6, -0.64, 0.48])
    perturbation = make_transform(
        rotation_about_axes(np.radians(0.3), np.radians(-0.2), np.radians(0.95)),
        0.3 * direction / np.linalg.norm(direction),
    )
    start = perturbation @ truth
    rte, rre = transform_errors(start, truth)
    assert rte > 0.25 and rre > 0.9
    settings = protocol_config("standard").icp
    refined = icp(
        src_xyz,
        ref_xyz,
        init=start,
        max_correspondence_distance=settings.max_correspondence_distance,
        max_iteration=settings.max_iteration,
        voxel_size=settings.voxel_size,
    ).transformation
    rte, rre = transform_errors(refined, truth)
    assert rte < 0.05 and rre < 0.1, (rte, rre)


def test_pair_lists_refine_perturbed_poses_back_to_the_truth(synthetic_mini, tmp_path):
    # the synthetic poses are exact, so ICP from them would barely move: give the pair lists
    # perturbed poses (10 cm and 0.4 degrees per frame) and check that ICP brings them back
    from dfgat.data.kitti import read_poses

    root = tmp_path / "perturbed"
    (root / "poses").mkdir(parents=True)
    (root / "sequences").symlink_to(synthetic_mini / "sequences")
    exact = read_poses(synthetic_mini / "poses" / "08.txt")
    rng = np.random.default_rng(0)
    moved = []
    for pose in exact:
        axis, direction = rng.normal(size=3), rng.normal(size=3)
        angles = np.radians(0.4) * axis / np.linalg.norm(axis)
        moved.append(
            pose @ make_transform(rotation_about_axes(*angles), 0.1 * direction / np.linalg.norm(direction))
        )
    np.savetxt(root / "poses" / "08.txt", np.stack(moved)[:, :3, :4].reshape(len(moved), 12))
    protocol = protocol_config("standard", splits={"test": [8]})
    build_pair_lists(root, protocol, tmp_path / "pairs", num_workers=1, progress=False)
    pairs = read_pair_list(pair_list_path(tmp_path / "pairs", "test"), protocol=protocol, split="test")
    truth = KittiOdometry(synthetic_mini)[8]
    start = KittiOdometry(root)[8]
    assert pairs
    before = []
    for pair in pairs:
        exact_transform = truth.relative_transform(pair.ref_frame, pair.src_frame)
        before.append(
            transform_errors(start.relative_transform(pair.ref_frame, pair.src_frame), exact_transform)
        )
        rte, rre = transform_errors(pair.transform, exact_transform)
        assert rte < 0.05 and rre < 0.1, (pair, rte, rre)
    assert max(rte for rte, _ in before) > 0.1 and max(rre for _, rre in before) > 0.3


def test_build_standard_lists_then_reuse(synthetic_mini, tmp_path):
    protocol = protocol_config("standard")
    summary = build_pair_lists(synthetic_mini, protocol, tmp_path, num_workers=2, progress=False)
    assert set(summary) == {"train", "val", "test"}
    dataset = KittiOdometry(synthetic_mini)
    for split, sequences in protocol.splits.items():
        pairs = read_pair_list(pair_list_path(tmp_path, split), protocol=protocol, split=split)
        assert pairs and {p.sequence for p in pairs} <= set(sequences)
        for pair in pairs:
            positions = dataset[pair.sequence].positions()
            assert (
                pair.distance
                <= 10.0
                < np.linalg.norm(positions[pair.src_frame + 1] - positions[pair.ref_frame])
            )
            # synthetic poses are exact, so ICP from them barely moves
            rte, rre = transform_errors(
                pair.transform, dataset[pair.sequence].relative_transform(pair.ref_frame, pair.src_frame)
            )
            assert rte < 0.05 and rre < 0.1
            assert 0.3 < pair.overlap <= 1.0 and pair.icp_fitness > 0.3
    modified = {split: pair_list_path(tmp_path, split).stat().st_mtime_ns for split in protocol.splits}
    again = build_pair_lists(synthetic_mini, protocol, tmp_path, num_workers=2, progress=False)
    assert all(info["reused"] for info in again.values())
    assert modified == {
        split: pair_list_path(tmp_path, split).stat().st_mtime_ns for split in protocol.splits
    }


def test_list_of_another_protocol_is_refused(synthetic_mini, tmp_path):
    mdgat = protocol_config("mdgat", splits={"test": [10]})
    build_pair_lists(synthetic_mini, mdgat, tmp_path, num_workers=1, progress=False)
    standard = protocol_config("standard", splits={"test": [10]})
    with pytest.raises(
        PairListError, match=r"test\.tsv: written by protocol 'mdgat'.*not by protocol 'standard'"
    ):
        read_pair_list(pair_list_path(tmp_path, "test"), protocol=standard, split="test")
    with pytest.raises(PairListError, match=r"written by protocol 'mdgat'"):
        build_pair_lists(synthetic_mini, standard, tmp_path, num_workers=1, progress=False)
    tweaked = protocol_config("mdgat", splits={"test": [10]}, max_distance=8.0)
    with pytest.raises(PairListError, match=r"fingerprint .* not by protocol 'mdgat' \(fingerprint"):
        read_pair_list(pair_list_path(tmp_path, "test"), protocol=tweaked, split="test")


def _pairs_command(root: Path, out: Path) -> list[str]:
    return [
        sys.executable,
        "-m",
        "dfgat.cli.pairs",
        f"data.root={root}",
        f"paths.pairs_dir={out}",
        "num_workers=1",
        "protocol.icp.voxel_size=0.0",
        f"hydra.run.dir={out}/run",
        "protocol.splits.val=[]",
        "protocol.splits.test=[]",
    ]


def test_killed_run_resumes_with_every_pair_once(synthetic_mini, tmp_path):
    out = tmp_path / "pairs"
    env = {**os.environ, "DFGAT_CONFIG_DIR": CONFIG_DIR}
    process = subprocess.Popen(
        _pairs_command(synthetic_mini, out),
        env=env,
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    journal = out / ".standard.journal.jsonl"
    deadline = time.time() + 240
    while time.time() < deadline and process.poll() is None:
        if journal.is_file() and len(journal.read_text().splitlines()) >= 3:  # header + 2 pairs
            break
        time.sleep(0.1)
    assert process.poll() is None, "the run finished before it could be killed; make the job bigger"
    os.killpg(process.pid, signal.SIGKILL)
    process.wait()
    done_before = len(journal.read_text().splitlines()) - 1
    assert done_before >= 2 and not pair_list_path(out, "train").exists()

    resumed = subprocess.run(_pairs_command(synthetic_mini, out), env=env, capture_output=True, text=True)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    pairs = read_pair_list(pair_list_path(out, "train"))
    keys = [p.key for p in pairs]
    assert len(keys) == len(set(keys)), "a pair was written twice"
    expected = []
    dataset = KittiOdometry(synthetic_mini)
    protocol = protocol_config("standard")
    for sequence in protocol.splits["train"]:
        expected += [
            (sequence, r, s)
            for r, s, _ in select_frame_pairs(dataset[sequence].positions(), protocol, sequence)
        ]
    assert sorted(keys) == sorted(expected)
    assert not journal.exists()
    assert f"{done_before} pairs already refined" in resumed.stdout + resumed.stderr


def test_list_built_from_other_scans_or_poses_is_refused(synthetic_mini, tmp_path):
    """A dataset regenerated with another seed (other poses) must not reuse the old pair list."""
    data = tmp_path / "data"
    shutil.copytree(synthetic_mini, data)
    mdgat = protocol_config("mdgat", splits={"test": [10]})
    build_pair_lists(data, mdgat, tmp_path / "pairs", num_workers=1, progress=False)
    from dfgat.data.kitti import KittiOdometry

    assert read_pair_list(pair_list_path(tmp_path / "pairs", "test"), mdgat, "test", KittiOdometry(data))
    poses = data / "poses" / "10.txt"
    rows = np.loadtxt(poses)
    rows[:, 3] += 0.5  # every pose moved: the old ground truth no longer holds
    np.savetxt(poses, rows)
    with pytest.raises(PairListError, match=r"test\.tsv: built from other data"):
        build_pair_lists(data, mdgat, tmp_path / "pairs", num_workers=1, progress=False)
    with pytest.raises(PairListError, match="scans or poses changed"):
        read_pair_list(pair_list_path(tmp_path / "pairs", "test"), mdgat, "test", KittiOdometry(data))
    rebuilt = build_pair_lists(data, mdgat, tmp_path / "pairs", num_workers=1, progress=False, overwrite=True)
    assert rebuilt["test"]["reused"] is False


def test_data_fingerprint_of_a_drive_without_pairs_file_is_the_earlier_versions(tmp_path):
    """Pair lists written before pairs files were read stay valid: without one, the fingerprint is
    the earlier formula (poses, calib, scan names and sizes); a pairs file changes it."""
    import hashlib

    from dfgat.data.pairs import data_fingerprint
    from helpers.kitti_layout import straight_drive, write_sequence

    world = np.random.default_rng(1).uniform(-20, 20, size=(2000, 3))
    write_sequence(tmp_path, 0, world, straight_drive(4, step=1.0))
    sequence = KittiOdometry(tmp_path)[0]
    earlier = hashlib.sha1()
    earlier.update(b"sequence 0\n")
    for path in (sequence.poses_path, sequence.directory / "calib.txt"):
        earlier.update(path.read_bytes() if path is not None and path.is_file() else b"-")
    for scan in sequence.scan_paths:
        earlier.update(f"{scan.name}:{scan.stat().st_size}\n".encode())
    before = data_fingerprint(KittiOdometry(tmp_path), [0])
    assert before == earlier.hexdigest()[:12]
    (sequence.directory / "pairs.jsonl").write_text('{"i": 0, "j": 1}\n')
    assert data_fingerprint(KittiOdometry(tmp_path), [0]) != before


def tiny_drive(root: Path, frames: int = 5) -> tuple[KittiOdometry, PairProtocol]:
    """A drive of `frames` scans (sequence 0) with scans last modified an hour ago, as a drive on disk is: a
    scan modified within the last seconds is hashed again every run (content_hash.RACY_SECONDS)."""
    from helpers.kitti_layout import TINY_PROTOCOL, straight_drive, write_sequence

    world = np.random.default_rng(2).uniform(-20, 20, size=(1500, 3))
    write_sequence(root, 0, world, straight_drive(frames, step=1.0))
    dataset = KittiOdometry(root)
    past = time.time() - 3600
    for scan in dataset[0].scan_paths:
        os.utime(scan, (past, past))
    return dataset, PairProtocol.from_config({**TINY_PROTOCOL, "splits": {"test": [0]}})


def shifted(scan: Path, metres: float) -> bytes:
    """The scan's bytes with every point moved `metres` along x: the same size, other points."""
    points = np.fromfile(scan, dtype=np.float32).reshape(-1, 4).copy()
    points[:, 0] += metres
    return points.tobytes()


def test_a_scan_rewritten_at_the_same_size_refuses_the_pair_list_by_name(tmp_path):
    """Issue 25, item 5: names and sizes agree, the content does not; the list is refused naming the
    scan, by dfgat-pairs and by the evaluation's read alike, and the original scan is accepted again."""
    dataset, protocol = tiny_drive(tmp_path / "data")
    build_pair_lists(dataset.root, protocol, tmp_path / "pairs", num_workers=1, progress=False)
    path = pair_list_path(tmp_path / "pairs", "test")
    pairs = read_pair_list(path, protocol, "test", dataset)
    scan = dataset[0].scan_paths[pairs[0].src_frame]
    original = scan.read_bytes()
    scan.write_bytes(shifted(scan, 3.0))
    assert len(scan.read_bytes()) == len(original)
    named = rf"{scan}: its content changed since the pair list .*test\.tsv was built"
    with pytest.raises(PairListError, match=named):
        read_pair_list(path, protocol, "test", KittiOdometry(dataset.root))
    with pytest.raises(PairListError, match=named):
        build_pair_lists(dataset.root, protocol, tmp_path / "pairs", num_workers=1, progress=False)
    scan.write_bytes(original)
    assert len(read_pair_list(path, protocol, "test", KittiOdometry(dataset.root))) == len(pairs)


def test_an_untouched_resume_reads_no_scan_again(tmp_path):
    """The content hashes are cached by size and mtime beside the lists: a second read hashes nothing,
    a touched scan (same bytes) is read again and still passes."""
    from dfgat.files.content_hash import CACHE_NAME, ContentHashes

    dataset, protocol = tiny_drive(tmp_path / "data")
    build_pair_lists(dataset.root, protocol, tmp_path / "pairs", num_workers=1, progress=False)
    path = pair_list_path(tmp_path / "pairs", "test")
    first = ContentHashes(tmp_path / "pairs" / CACHE_NAME)
    pairs = read_pair_list(path, protocol, "test", dataset, hashes=first)
    used = {frame for pair in pairs for frame in (pair.src_frame, pair.ref_frame)}
    assert first.computed == 0  # dfgat-pairs hashed them and saved the cache
    scan = dataset[0].scan_paths[min(used)]
    os.utime(scan)  # touched now: its mtime no longer matches the cache
    touched = ContentHashes(tmp_path / "pairs" / CACHE_NAME)
    assert read_pair_list(path, protocol, "test", dataset, hashes=touched) and touched.computed == 1
    resumed = ContentHashes(tmp_path / "pairs" / CACHE_NAME)
    read_pair_list(path, protocol, "test", dataset, hashes=resumed)
    assert resumed.computed == 1  # the touched scan is racily recent: hashed again, not trusted by mtime
    past = time.time() - 60
    os.utime(scan, (past, past))
    settled = ContentHashes(tmp_path / "pairs" / CACHE_NAME)
    read_pair_list(path, protocol, "test", dataset, hashes=settled)
    again = ContentHashes(tmp_path / "pairs" / CACHE_NAME)
    read_pair_list(path, protocol, "test", dataset, hashes=again)
    assert (settled.computed, again.computed) == (1, 0)


def test_a_pair_list_of_an_earlier_dfgat_is_refused_with_what_to_rerun(tmp_path):
    """A list without the content hashes of its scans (an earlier dfgat's) is refused in one line that
    says how to rebuild it, by the reader and by dfgat-pairs; overwrite=true rebuilds the same list."""
    dataset, protocol = tiny_drive(tmp_path / "data")
    build_pair_lists(dataset.root, protocol, tmp_path / "pairs", num_workers=1, progress=False)
    path = pair_list_path(tmp_path / "pairs", "test")
    lines = path.read_text().splitlines(keepends=True)
    path.write_text("".join(line for line in lines if not line.startswith("# scans:")))
    message = r"written by an earlier dfgat \(no content hashes.*dfgat-pairs overwrite=true"
    with pytest.raises(PairListError, match=message):
        read_pair_list(path, protocol, "test", dataset)
    with pytest.raises(PairListError, match=message):
        build_pair_lists(dataset.root, protocol, tmp_path / "pairs", num_workers=1, progress=False)
    build_pair_lists(
        dataset.root, protocol, tmp_path / "pairs", num_workers=1, progress=False, overwrite=True
    )
    assert path.read_text() == "".join(lines)


def test_a_scan_rewritten_between_a_kill_and_the_resume_is_refined_again(tmp_path, monkeypatch):
    """The refinement journal is keyed by the scans' content: pairs refined from the old scan are not
    carried into the resumed list."""
    import dfgat.data.pairs.build as pairs_module

    dataset, protocol = tiny_drive(tmp_path / "data", frames=12)
    refine, refined = pairs_module._refine, []

    def killed_after_one(job):
        if refined:
            raise KeyboardInterrupt  # the kill, after one pair reached the journal
        refined.append(job)
        return refine(job)

    monkeypatch.setattr(pairs_module, "_refine", killed_after_one)
    with pytest.raises(KeyboardInterrupt):
        build_pair_lists(dataset.root, protocol, tmp_path / "pairs", num_workers=1, progress=False)
    journal = tmp_path / "pairs" / ".tiny.journal.jsonl"
    assert len(journal.read_text().splitlines()) == 2  # the header and one refined pair

    def counted(job):
        refined.append(job)
        return refine(job)

    refined.clear()
    monkeypatch.setattr(pairs_module, "_refine", counted)
    scan = dataset[0].scan_paths[0]
    scan.write_bytes(shifted(scan, 3.0))
    summary = build_pair_lists(dataset.root, protocol, tmp_path / "pairs", num_workers=1, progress=False)
    assert len(refined) == summary["test"]["pairs"] + summary["test"]["dropped"] > 1


def turning_drive(num_frames: int, step: float) -> np.ndarray:
    """(F, 4, 4) LiDAR poses: straight, a 90-degree turn over frames 90-110, straight again."""
    poses, position, yaw = [], np.zeros(3), 0.0
    turn = range(90, 110)
    for frame in range(num_frames):
        poses.append(make_transform(rotation_about_axes(0.0, 0.0, yaw), position.copy()))
        position = position + step * np.array([np.cos(yaw), np.sin(yaw), 0.0])
        yaw += np.pi / 2 / len(turn) if frame in turn else 0.0
    return np.stack(poses)


def test_shared_voxel_share_is_the_common_share_of_the_larger_scan():
    xyz = np.random.default_rng(0).uniform(-10, 10, size=(5000, 3))
    keys = world_voxel_keys(xyz, np.eye(4), voxel_size=0.5)
    assert shared_voxel_share(keys, keys) == 1.0
    moved = world_voxel_keys(xyz[:2500], np.eye(4), voxel_size=0.5)
    assert 0.4 < shared_voxel_share(keys, moved) < 0.6  # half the points, about half the voxels
    far = world_voxel_keys(xyz, make_transform(np.eye(3), np.array([100.0, 0, 0])), voxel_size=0.5)
    assert shared_voxel_share(keys, far) == 0.0
    assert shared_voxel_share(keys, np.zeros(0, dtype=np.int64)) == 0.0


def test_overlap_partners_on_a_narrow_field_drive(tmp_path):
    """A forward-looking 70-degree sensor walking 0.15 m a frame through a walled corridor that turns:
    the fixed 3-30 m window of the old own_finetune protocol pairs scans that do not see the same
    walls (after the turn, or 30 m further than the sensor sees), so most of its candidates fail the
    overlap check; partners chosen by predicted overlap pass it, several per frame."""
    rng = np.random.default_rng(3)
    corridor = turning_drive(300, step=0.15)  # built on beyond the drive's end, so the last scans see walls
    poses = corridor[:200]
    # a corridor along the path: walls 2 m either side, floor and ceiling
    along = np.repeat(corridor, 60, axis=0)
    side, up = rng.choice([-2.0, 2.0], size=len(along)), rng.uniform(-0.8, 1.5, size=len(along))
    forward = rng.uniform(-0.5, 0.5, size=len(along))
    local = np.stack([forward, side, up], axis=1)
    local[::4, 1] = rng.uniform(-2.0, 2.0, size=len(local[::4]))  # floor and ceiling
    local[::4, 2] = rng.choice([-0.8, 1.5], size=len(local[::4]))
    walls = np.einsum("nij,nj->ni", along[:, :3, :3], local) + along[:, :3, 3]
    write_sequence(tmp_path / "kitti", 0, walls, poses, max_range=12.0, field_of_view_deg=70.0)
    sequence = KittiOdometry(tmp_path / "kitti")[0]
    one_drive = {"train": [0], "val": [0], "test": [0]}
    overlap = protocol_config("own_finetune", icp={"enabled": False}, splits=one_drive)
    window = protocol_config(
        "own_finetune",
        icp={"enabled": False},
        splits=one_drive,
        partner="random_within",
        min_distance=3.0,
        max_distance=30.0,
        partners_per_frame=1,
        distance_band_of_median_range=None,
    )
    for protocol in (overlap, window):  # the ICP stage's overlap check, on every candidate
        build_pair_lists(
            tmp_path / "kitti", protocol, tmp_path / protocol.partner, num_workers=1, progress=False
        )
    by_overlap = build_pair_lists(
        tmp_path / "kitti", overlap, tmp_path / "overlap", num_workers=1, progress=False
    )
    # the lists are reused the second time; count kept pairs from the files
    kept = {
        p: len(read_pair_list(pair_list_path(tmp_path / p, "train"))) for p in ("overlap", "random_within")
    }
    assert by_overlap["train"]["reused"]
    candidates = select_overlap_pairs(sequence, overlap, 0, overlap.frame_range("train", len(sequence)))
    assert len(candidates) >= 2.0 * overlap.frame_range("train", 200)[1] * 0.9, "several partners a frame"
    assert kept["overlap"] >= 0.9 * len(candidates), "predicted overlap holds after the check"
    assert kept["overlap"] >= 150 and kept["overlap"] > 3 * kept["random_within"]
    test_pairs = len(read_pair_list(pair_list_path(tmp_path / "overlap", "test")))
    assert test_pairs >= 30
    # partners stay along the view: every kept pair lies within the sensor's 12 m range
    assert all(p.distance < 12.0 for p in read_pair_list(pair_list_path(tmp_path / "overlap", "train")))
    assert candidates == select_overlap_pairs(sequence, overlap, 0, overlap.frame_range("train", 200)), (
        "seeded"
    )


def test_overlap_settings_belong_to_the_overlap_partner():
    with pytest.raises(ValueError, match=r"partners_per_frame apply to partner 'overlap' only"):
        protocol_config("standard", partners_per_frame=3)
    with pytest.raises(ValueError, match=r"predicted overlap band \[0.8, 0.2\]"):
        protocol_config("own_finetune", min_predicted_overlap=0.8, max_predicted_overlap=0.2)
    with pytest.raises(ValueError, match="partner 'overlap' chooses from the scans"):
        select_frame_pairs(np.zeros((5, 3)), protocol_config("own_finetune"), sequence=0)
    # the distance rules' settings hash as before: no overlap key in their fingerprints
    assert "partners_per_frame" not in protocol_config("standard").to_dict()


def test_overlap_partners_on_the_synthetic_rosette_drive(tmp_path):
    """The rosette preset's short indoor walk (200 scans, 30 m, 70 x 77 degrees forward), paired by
    predicted overlap under protocol own_finetune: hundreds of train and tens of test candidates, and
    nearly all of them pass the overlap check that a 3-30 m window failed on such drives."""
    from dfgat.geometry.registration import voxel_overlap

    generate_config_drive(tmp_path, "synthetic_rosette_indoor", "livox_avia")
    sequence = KittiOdometry(tmp_path)[0]
    protocol = protocol_config("own_finetune", splits={"train": [0], "val": [0], "test": [0]})
    chosen = {
        split: select_overlap_pairs(sequence, protocol, 0, protocol.frame_range(split, len(sequence)))
        for split in ("train", "val", "test")
    }
    assert len(chosen["train"]) >= 150 and len(chosen["test"]) >= 30 and len(chosen["val"]) >= 10
    overlaps = [
        voxel_overlap(
            sequence.read_scan(src).xyz,
            sequence.read_scan(ref).xyz,
            sequence.relative_transform(ref, src),
            0.3,
        )[0]
        for ref, src, _ in chosen["test"]
    ]
    assert np.mean(np.asarray(overlaps) >= protocol.min_overlap) >= 0.9
