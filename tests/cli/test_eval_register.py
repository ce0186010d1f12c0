"""The registration benchmark (dfgat-eval), dfgat-register, and the weights bundles."""

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import OmegaConf, open_dict

from dfgat.checkpoints import CheckpointError
from dfgat.cli.register import main as register_main
from dfgat.cli.register import read_transform, transform_paths, write_transform
from dfgat.eval.benchmark import (
    PairRecord,
    ThresholdRecord,
    matching_values,
    pair_record,
    summarise,
    threshold_summary,
)
from dfgat.eval.pairs import ground_truth_after_turn, random_heading
from dfgat.geometry.se3 import apply, invert, make_transform, rotation_about_axes
from dfgat.metrics.registration import CM_PER_M, is_success, transform_errors
from dfgat.models.backbone import KPConvBackbone
from dfgat.models.matcher import DFGATMatcher
from dfgat.pipelines.poses import RegistrationResult
from dfgat.weights import (
    DEFAULT_WEIGHTS,
    MODEL_CARD,
    SHIPPED_BUNDLES,
    export_weights,
    load_weights,
    weights_path,
)
from helpers.configs import compose_config
from helpers.paths import SHARED_REAL

REAL = SHARED_REAL / "hdl64" / "velodyne"


# ---------------------------------------------------------------------------------------------
# Benchmark maths on hand-made values


def record(method, rte_cm, rre_deg, ratio=math.nan, p=math.nan, a=math.nan, r=math.nan):
    success = bool(is_success(rte_cm / CM_PER_M, rre_deg))
    return PairRecord(method, 8, 1, 0, rte_cm, rre_deg, success, 10, ratio, p, a, r, math.nan, 1.0)


def test_summary_on_hand_made_records():
    records = [
        record("dfgat", 10.0, 0.2, 0.5, p=1.0, a=1.0, r=0.5),
        record("dfgat", 30.0, 0.4, 0.04, p=0.0, a=0.5, r=0.0),
        record("dfgat", 500.0, 20.0, 0.0, p=0.5, a=0.6, r=0.25),
        record("fpfh_ransac", 20.0, 1.0),
    ]
    summary = summarise(records)
    dfgat = summary["dfgat"]
    assert dfgat["success"] == pytest.approx(200 / 3) and dfgat["failure_rate"] == pytest.approx(100 / 3)
    # errors over the successful pairs, and over all
    assert dfgat["rte_cm_mean"] == pytest.approx(20.0) and dfgat["rte_cm_std"] == pytest.approx(10.0)
    assert dfgat["rre_deg_mean"] == pytest.approx(0.3)
    assert dfgat["rte_cm_mean_all"] == pytest.approx(540 / 3)
    assert dfgat["inlier_ratio"] == pytest.approx(100 * 0.54 / 3)
    assert dfgat["feature_match_recall"] == pytest.approx(100 / 3)  # only the 50 % pair reaches 5 %
    # F1 from the pair-averaged precision (0.5) and recall (0.25), not an average of F1s
    assert dfgat["matching"]["precision"] == pytest.approx(50.0)
    assert dfgat["matching"]["f1"] == pytest.approx(100 * 2 * 0.5 * 0.25 / 0.75)
    assert summary["fpfh_ransac"]["matching"] is None and summary["fpfh_ransac"]["success"] == 100.0
    assert list(summary) == ["fpfh_ransac", "dfgat"]  # the table's order, not the records'


def test_pair_records_take_the_metrics_units_and_success_rule():
    def result(yaw_deg, translation):
        pose = make_transform(rotation_about_axes(0, 0, np.radians(yaw_deg)), np.array(translation))
        return RegistrationResult(pose, 0.5, 0.1, 7, {"pose": 0.25, "icp": 0.5})

    inside = pair_record("dfgat", (8, 1, 0), result(4.0, [1.5, 0.0, 0.0]), np.eye(4), inlier_ratio=0.3)
    assert (inside.method, inside.sequence, inside.src_frame, inside.ref_frame) == ("dfgat", 8, 1, 0)
    assert inside.rte_cm == pytest.approx(150.0) and inside.rre_deg == pytest.approx(4.0)
    assert inside.success is True  # 1.5 m < 2 m and 4 deg < 5 deg (swapped thresholds would fail it)
    assert (inside.num_matches, inside.time_s, inside.inlier_ratio) == (7, 0.75, 0.3)
    assert pair_record("dfgat", (8, 1, 0), result(0.0, [2.0, 0.0, 0.0]), np.eye(4)).success is False
    assert pair_record("dfgat", (8, 1, 0), result(6.0, [0.1, 0.0, 0.0]), np.eye(4)).success is False


def test_threshold_table_f1_comes_from_the_averaged_precision_and_recall():
    rows = threshold_summary(
        [ThresholdRecord("dfgat", 0.1, 1.0, 0.0), ThresholdRecord("dfgat", 0.1, 0.0, 1.0)]
        + [ThresholdRecord("mdgat", 0.0, 0.5, 0.5)]
    )
    assert [(row["method"], row["threshold"]) for row in rows] == [("mdgat", 0.0), ("dfgat", 0.1)]
    dfgat = rows[1]
    assert dfgat["precision"] == pytest.approx(50.0) and dfgat["recall"] == pytest.approx(50.0)
    # from the averaged P = R = 0.5, not the mean of the two pairs' F1 (both 0)
    assert dfgat["f1"] == pytest.approx(50.0)


def test_matching_values_on_hand_made_keypoints():
    rng = np.random.default_rng(0)
    src = rng.uniform(-30, 30, (6, 3)) * np.array([1, 1, 0.1])
    truth = make_transform(rotation_about_axes(0, 0, np.radians(30)), np.array([5.0, 1.0, 0.0]))
    ref = apply(truth, src)
    ref[5] += 3.0  # keypoint 5 has no partner within 0.5 m
    matches = np.array([[0, 0], [1, 1], [2, 3], [5, 5]])  # 2 right, 2 wrong (2 -> 3, 5 has none)
    precision, accuracy, recall, matchable = matching_values(src, ref, matches, truth, 0.5)
    assert precision == pytest.approx(2 / 4)
    assert recall == pytest.approx(2 / 5)
    assert accuracy == pytest.approx(2 / 6)  # no true negative: 5 was matched although it has none
    assert matchable == pytest.approx(5 / 6)  # 5 of 6 keypoints have a partner
    assert matching_values(src, ref, np.zeros((0, 2), dtype=np.int64), truth, 0.5) == (
        0.0,
        pytest.approx(1 / 6),
        0.0,
        pytest.approx(5 / 6),
    )
    # MDGAT's rule: a second source keypoint beside keypoint 0 also counts as matched (one-way),
    # the mutual rule leaves one of the two without a partner
    crowded = np.vstack([src, src[:1] + [0.2, 0.0, 0.0]])
    mutual = matching_values(crowded, ref, matches, truth, 0.5)[3]
    one_way = matching_values(crowded, ref, matches, truth, 0.5, gt_rule="mdgat")[3]
    assert (mutual, one_way) == (pytest.approx(5 / 7), pytest.approx(6 / 7))


def test_random_headings_cover_the_circle_and_keep_the_ground_truth():
    turns = [random_heading(0, 8, frame) for frame in range(200)]
    yaws = np.degrees([np.arctan2(t[1, 0], t[0, 0]) for t in turns])
    assert yaws.min() < -150 and yaws.max() > 150
    tilts = [
        transform_errors(t, make_transform(rotation_about_axes(0, 0, np.radians(y)), np.zeros(3)))[1]
        for t, y in zip(turns, yaws)
    ]
    assert max(tilts) < 2.0 * math.sqrt(2) + 1e-6
    assert np.allclose(turns[0], random_heading(0, 8, 0))  # seeded
    points = np.random.default_rng(1).normal(size=(10, 3))
    truth = make_transform(rotation_about_axes(0.01, 0, 0.2), np.array([9.0, 0.5, 0.1]))
    turned = apply(turns[3], points)
    assert np.allclose(apply(ground_truth_after_turn(truth, turns[3]), turned), apply(truth, points))


# ---------------------------------------------------------------------------------------------
# Weights bundles


def tiny_networks():
    backbone = KPConvBackbone(base_channels=8, num_levels=2, descriptor_dim=8)
    cfg = compose_config(
        "train",
        [
            "model.matcher.width=16",
            "model.matcher.gnn.num_layers=2",
            "cache_features.descriptor_dim=8",
            "datamodule.num_keypoints=32",
        ],
    )
    from hydra.utils import instantiate

    module = instantiate(cfg.model)
    return backbone, module


def write_tiny_checkpoints(folder: Path, match_threshold: float = 0.2):
    """folder/backbone.pt and folder/matcher.ckpt (trained with `match_threshold`) of tiny networks."""
    backbone, module = tiny_networks()
    torch.save(
        {"backbone_config": backbone.config, "state_dict": backbone.state_dict()}, folder / "backbone.pt"
    )
    torch.save(
        {
            "state_dict": {f"matcher.{k}": v for k, v in module.matcher.state_dict().items()},
            "matcher_config": module.matcher.config,
            "hyper_parameters": {"match_threshold": match_threshold},
            "epoch": 11,
            "global_step": 204,
        },
        folder / "matcher.ckpt",
    )
    return backbone


def test_weights_round_trip_and_bad_files(tmp_path):
    backbone = write_tiny_checkpoints(tmp_path, match_threshold=0.2)
    path = export_weights(
        tmp_path / "backbone.pt", tmp_path / "matcher.ckpt", tmp_path / "bundle.pt", metadata={"data": "x"}
    )
    weights = load_weights(path)
    assert isinstance(weights.matcher, DFGATMatcher) and weights.inference["match_threshold"] == 0.2
    assert weights.metadata["data"] == "x" and len(weights.metadata["matcher_sha1"]) == 40
    # how far each network trained: the matcher's Lightning checkpoint records it, the bare backbone not
    assert weights.metadata["matcher_epoch"] == 11 and weights.metadata["matcher_global_step"] == 204
    assert "backbone_epoch" not in weights.metadata
    for name, original in backbone.state_dict().items():
        restored = weights.backbone.state_dict()[name]
        assert restored.dtype == original.dtype
        assert torch.allclose(restored, original, rtol=1e-3, atol=1e-4)  # stored in float16
    (tmp_path / "corrupt.pt").write_bytes(path.read_bytes()[:1000])
    with pytest.raises(CheckpointError, match="corrupt.pt: not a readable dfgat weights file"):
        load_weights(tmp_path / "corrupt.pt")
    with pytest.raises(CheckpointError, match="backbone.pt: not a dfgat weights bundle"):
        load_weights(tmp_path / "backbone.pt")
    with pytest.raises(CheckpointError, match="missing.pt: no such dfgat weights file"):
        load_weights(tmp_path / "missing.pt")
    with pytest.raises(CheckpointError, match="records no matcher_config"):
        export_weights(tmp_path / "backbone.pt", tmp_path / "backbone.pt", tmp_path / "x.pt")


def test_a_bundle_missing_an_entry_or_with_a_bad_config_is_refused_by_name(tmp_path, capsys):
    """Before: a KeyError or TypeError traceback from deep inside the model constructors."""
    write_tiny_checkpoints(tmp_path, match_threshold=0.2)
    bundle = torch.load(
        export_weights(tmp_path / "backbone.pt", tmp_path / "matcher.ckpt", tmp_path / "b.pt"),
        weights_only=True,
    )
    torch.save({k: v for k, v in bundle.items() if k != "matcher_state"}, tmp_path / "lacking.pt")
    with pytest.raises(
        CheckpointError, match=r"lacking.pt: this dfgat weights bundle lacks \['matcher_state'\]"
    ):
        load_weights(tmp_path / "lacking.pt")
    typo = {**bundle, "backbone_config": {**bundle["backbone_config"], "first_voxel_siz": 0.5}}
    torch.save(typo, tmp_path / "typo.pt")
    with pytest.raises(
        CheckpointError, match="typo.pt: entry backbone_config.first_voxel_siz: not one dfgat knows"
    ):
        load_weights(tmp_path / "typo.pt")
    bad = {**bundle, "matcher_config": {k: v for k, v in bundle["matcher_config"].items() if k != "heads"}}
    torch.save(bad, tmp_path / "bad.pt")
    with pytest.raises(CheckpointError, match="bad.pt: its matcher_config is not valid"):
        load_weights(tmp_path / "bad.pt")
    # the command line says it in one line
    scan = tmp_path / "scan.npy"
    np.save(scan, np.random.default_rng(0).normal(size=(5000, 3)).astype(np.float32))
    assert (
        register_main(
            [str(scan), str(scan), "--weights", str(tmp_path / "typo.pt"), "--out", str(tmp_path / "o/")]
        )
        == 2
    )
    error = capsys.readouterr().err
    assert "typo.pt: entry backbone_config.first_voxel_siz: not one dfgat knows" in error
    assert "Traceback" not in error


def test_an_exported_bundle_keeps_the_inference_settings_it_was_given(tmp_path):
    write_tiny_checkpoints(tmp_path, match_threshold=0.2)
    given = export_weights(
        tmp_path / "backbone.pt",
        tmp_path / "matcher.ckpt",
        tmp_path / "given.pt",
        inference={"match_threshold": 0.4, "num_keypoints": 128},
    )
    assert load_weights(given).inference == {
        "num_keypoints": 128,
        "keypoint_radius": 0.9,
        "patch_size": 32,
        "match_threshold": 0.4,
    }
    # without a setting of its own, the bundle takes the one the matcher was trained with
    trained = export_weights(tmp_path / "backbone.pt", tmp_path / "matcher.ckpt", tmp_path / "trained.pt")
    assert load_weights(trained).inference["match_threshold"] == 0.2


def test_a_new_matcher_on_a_bundles_backbone_keeps_the_backbones_record(tmp_path):
    write_tiny_checkpoints(tmp_path, match_threshold=0.2)
    first = export_weights(tmp_path / "backbone.pt", tmp_path / "matcher.ckpt", tmp_path / "first.pt")
    second = export_weights(first, tmp_path / "matcher.ckpt", tmp_path / "second.pt")
    before, after = load_weights(first), load_weights(second)
    # the backbone's record is the checkpoint it was trained as, not the bundle file it came from
    for key in ("backbone_checkpoint", "backbone_sha1"):
        assert after.metadata[key] == before.metadata[key]
    assert after.metadata["backbone_checkpoint"] == "backbone.pt"
    assert len(after.metadata["backbone_bundle_sha1"]) == 40
    for name, weight in before.backbone.state_dict().items():
        torch.testing.assert_close(after.backbone.state_dict()[name], weight)  # float16 both times: exact


def test_shipped_weights_load_and_have_a_model_card():
    assert DEFAULT_WEIGHTS.stat().st_size < 20 * 2**20
    weights = load_weights()
    assert weights.inference["num_keypoints"] == 256
    card = MODEL_CARD.read_text()
    for needed in ("dfgat-recipe recipe=shipped_weights", "Training data", "Known limits", "success"):
        assert needed in card


def test_the_bundles_dfgat_ships_are_found_by_name_and_a_file_of_that_name_wins(tmp_path, monkeypatch):
    """weights=multisensor (recipe=campaign's bundle, 512 keypoints) and weights=shipped resolve to
    the package's files wherever dfgat runs; a file called `multisensor` in the working directory is
    taken as the path it is; both bundles are in the model card."""
    assert weights_path(None) == weights_path("shipped") == DEFAULT_WEIGHTS
    multisensor = load_weights("multisensor")
    assert multisensor.path == SHIPPED_BUNDLES["multisensor"] and multisensor.path.stat().st_size < 20 * 2**20
    assert multisensor.inference["num_keypoints"] == 512 and multisensor.inference["keypoint_radius"] == 1.5
    assert "recipe=campaign" in multisensor.metadata["commands"]
    card = MODEL_CARD.read_text()
    assert "dfgat_multisensor.pt" in card and "weights=multisensor" in card
    monkeypatch.chdir(tmp_path)
    Path("multisensor").write_bytes(b"not a bundle")
    assert weights_path("multisensor") == Path("multisensor")
    with pytest.raises(CheckpointError, match="multisensor"):
        load_weights("multisensor")


# ---------------------------------------------------------------------------------------------
# dfgat-register


def test_register_rejects_bad_input_by_name(tmp_path, capsys):
    (tmp_path / "empty.bin").write_bytes(b"")
    np.save(tmp_path / "tiny.npy", np.random.default_rng(0).normal(size=(50, 3)).astype(np.float32))
    (tmp_path / "scan.las").write_bytes(b"LASF")
    for name in ("empty.bin", "tiny.npy", "scan.las", "missing.bin"):
        assert register_main([str(tmp_path / name), str(tmp_path / "tiny.npy")]) == 2
        error = capsys.readouterr().err
        assert name in error, error
        assert error.startswith("dfgat-register: error: ") and error.count("\n") == 1, error
    if not torch.cuda.is_available():
        assert register_main([str(tmp_path / "tiny.npy")] * 2 + ["--device", "cuda"]) == 2
        assert "device='cuda': this torch build sees no CUDA GPU" in capsys.readouterr().err
    assert register_main([str(tmp_path / "tiny.npy")] * 2 + ["--fine-radius", "-1"]) == 2
    assert "--fine-radius -1.0: expected a radius in metres >= 0" in capsys.readouterr().err
    (tmp_path / "gt.txt").write_text("1 2 3\n")
    with pytest.raises(ValueError, match="gt.txt: holds"):
        read_transform(tmp_path / "gt.txt")


def test_register_outputs_never_destroy_and_are_checked_before_any_work(tmp_path, capsys):
    scan = tmp_path / "scan.npy"
    np.save(scan, np.zeros((10, 3), np.float32))  # would be refused later for its size: outputs first
    (tmp_path / "pose.txt").write_text("earlier result\n")
    cases = [
        (["--out", str(tmp_path / "pose")], "pose.txt: exists; pass --force"),
        (["--out", str(tmp_path / "scan.npy")], "scan.npy: is one of the inputs"),
        (["--png", str(tmp_path / "m.jpg")], "expected a file name ending in .png"),
        (["--png", str(scan.with_suffix(".png")), "--out", str(tmp_path / "scan")], "is one of the inputs"),
        (["--threads", "-1"], "--threads -1: expected a whole number >= 1"),
    ]
    for extra, message in cases:
        assert register_main([str(scan), str(scan), *extra]) == 2
        assert message in capsys.readouterr().err
    assert (tmp_path / "pose.txt").read_text() == "earlier result\n"
    assert np.load(scan).shape == (10, 3)
    # a folder (existing, or named with a trailing slash) gets transform.* inside it
    assert transform_paths(str(tmp_path) + "/")[0] == tmp_path / "transform.txt"
    written = write_transform(transform_paths(f"{tmp_path}/results/"), np.eye(4))
    assert [p.name for p in written] == ["transform.txt", "transform.npy", "transform.kitti.txt"]
    assert not list((tmp_path / "results").glob(".*.tmp"))


def test_register_says_when_a_pose_cannot_be_trusted(tmp_path, capsys):
    rng = np.random.default_rng(0)
    np.save(tmp_path / "one_point.npy", np.tile([[3.0, 4.0, 0.5]], (5000, 1)).astype(np.float32))
    # two unrelated sparse clouds: nothing to register, whatever pose comes out
    for name in ("sparse.npy", "other.npy"):
        np.save(tmp_path / name, rng.uniform(-25, 25, size=(1500, 3)).astype(np.float32))
    for name in ("one_point.npy", "sparse.npy"):
        out = tmp_path / name.replace(".npy", "_pose")
        code = register_main([str(tmp_path / name), str(tmp_path / "other.npy"), "--out", str(out)])
        error = capsys.readouterr().err
        assert code == 3, error  # 2 is a user error's
        assert "registered: false" in error and ("voxels" in error or "inlier correspondences" in error)
        assert not out.with_suffix(".txt").exists()


def turned_real_pair(tmp_path, seed=0):
    """Frames 000000 (target) and 000002 (source, turned about its origin); the ICP-refined reference."""
    from dfgat.data.io import read_points
    from dfgat.geometry.registration import icp
    from dfgat.geometry.se3 import invert

    target, source = (read_points(REAL / f"{frame:06d}.bin").xyz for frame in (0, 2))
    reference = icp(
        source,
        target,
        init=np.eye(4),
        max_correspondence_distance=1.0,
        max_iteration=100,
        voxel_size=0.2,
        method="point_to_plane",
    ).transformation
    turn = random_heading(seed, 0, 2)
    np.save(tmp_path / "source_turned.npy", apply(turn, source.astype(np.float64)).astype(np.float32))
    truth = reference @ invert(turn)
    np.savetxt(tmp_path / "reference.txt", truth)
    return tmp_path / "source_turned.npy", REAL / "000000.bin", truth


@pytest.mark.skipif(not REAL.is_dir(), reason="../shared/data/real/hdl64 is not present")
def test_register_real_scans_at_a_new_heading(tmp_path, capsys):
    source, target, truth = turned_real_pair(tmp_path)
    yaw = np.degrees(np.arctan2(truth[1, 0], truth[0, 0]))
    assert abs(yaw) > 20  # the turn is a real one
    out = tmp_path / "out" / "pose"
    code = register_main(
        [
            str(source),
            str(target),
            "--gt",
            str(tmp_path / "reference.txt"),
            "--out",
            str(out),
            "--png",
            str(tmp_path / "m.png"),
        ]
    )
    printed = capsys.readouterr().out
    assert code == 0, printed
    estimate = np.loadtxt(out.with_suffix(".txt"))
    rte, rre = transform_errors(estimate, truth)
    assert rte < 2.0 and rre < 5.0, (rte, rre)
    assert np.allclose(np.load(out.with_suffix(".npy")), estimate)
    assert np.loadtxt(out.with_name("pose.kitti.txt")).shape == (12,)
    assert "RTE" in printed and "time:" in printed
    # the same scans in map coordinates 1e7 m from the origin (float64 files): the same pose
    offset = np.array([1.0e7, -2.0e7, 30.0])
    np.save(tmp_path / "far_src.npy", np.load(source).astype(np.float64) + offset)
    from dfgat.data.io import read_points

    np.save(tmp_path / "far_ref.npy", read_points(target).xyz.astype(np.float64) + offset)
    far = tmp_path / "far"
    assert (
        register_main([str(tmp_path / "far_src.npy"), str(tmp_path / "far_ref.npy"), "--out", f"{far}/"]) == 0
    )
    shift = np.eye(4)
    shift[:3, 3] = offset
    local = invert(shift) @ np.loadtxt(far / "transform.txt") @ shift
    # centred on the target instead of the sensor, the keypoint encoder sees other coordinates: a
    # pose as good, not the same bits (a float32 cast of 1e7 m coordinates would quantise to 1 m)
    rte, rre = transform_errors(local, truth)
    assert rte < 0.2 and rre < 0.5, (rte, rre)
    from PIL import Image

    image = np.asarray(Image.open(tmp_path / "m.png").convert("RGB"))
    assert image.ndim == 3 and image.std() > 0


@pytest.mark.skipif(not REAL.is_dir(), reason="../shared/data/real/hdl64 is not present")
def test_register_with_the_multisensor_bundle_by_name(tmp_path, capsys):
    """`--weights multisensor` registers the turned real pair, refined by ICP as the fine-tune recipe
    recommends indoors (`--icp`)."""
    source, target, truth = turned_real_pair(tmp_path, seed=1)
    out = tmp_path / "pose"
    assert (
        register_main([str(source), str(target), "--weights", "multisensor", "--icp", "--out", f"{out}/"])
        == 0
    )
    rte, rre = transform_errors(np.loadtxt(out / "transform.txt"), truth)
    assert rte < 0.2 and rre < 0.5, (rte, rre)
    assert "ICP: fitness" in capsys.readouterr().out


# ---------------------------------------------------------------------------------------------
# dfgat-eval end to end on the small synthetic dataset


def eval_config(root, pairs_dir, output_dir, *extra):
    cfg = compose_config(
        "eval",
        [
            f"data.root={root}",
            "data=synthetic_mini",
            f"paths.pairs_dir={pairs_dir}",
            "protocol.splits={train:[0],val:[6],test:[10]}",
            "num_pairs=2",
            *extra,
        ],
    )
    with open_dict(cfg):
        cfg.hydra.runtime.output_dir = str(output_dir)
        cfg.hydra.job.num = 0
    HydraConfig.instance().set_config(cfg)
    return cfg


def test_eval_prints_the_three_tables_and_resumes(synthetic_mini, tmp_path, capsys):
    from dfgat.data.pairs import PairProtocol, build_pair_lists
    from dfgat.workflow.evaluation import evaluate_registration

    pairs_dir = tmp_path / "pairs"
    cfg = eval_config(synthetic_mini, pairs_dir, tmp_path / "run")
    build_pair_lists(
        synthetic_mini,
        PairProtocol.from_config(OmegaConf.to_container(cfg.protocol, resolve=True)),
        pairs_dir,
        num_workers=1,
        progress=False,
    )
    methods = "methods=[icp_identity,fpfh_ransac,keypoints_ransac,dfgat,dfgat_icp]"
    summary = evaluate_registration(
        eval_config(synthetic_mini, pairs_dir, tmp_path / "run", methods, "robustness=true")
    )
    printed = capsys.readouterr().out
    for title in ("Table 1", "Table 2", "Table 3", "DFGAT + ICP", "FPFH + RANSAC"):
        assert title in printed
    run = tmp_path / "run"
    with open(run / "pairs.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 2 * 5 and {"rte_cm", "rre_deg", "time_backbone_s", "f1"} <= set(rows[0])
    saved = json.loads((run / "summary.json").read_text())
    assert saved["robustness"] is True and set(saved["methods"]) == {
        "icp_identity",
        "fpfh_ransac",
        "keypoints_ransac",
        "dfgat",
        "dfgat_icp",
    }
    dfgat = [r for r in rows if r["method"] == "dfgat"]
    assert saved["methods"]["dfgat"]["success"] == pytest.approx(50.0 * sum(int(r["success"]) for r in dfgat))
    assert (run / "report" / "report.md").is_file() and (run / "thresholds.csv").is_file()
    # the pairs of a rerun into the same folder are read back, not computed again
    again = evaluate_registration(
        eval_config(synthetic_mini, pairs_dir, tmp_path / "run", methods, "robustness=true")
    )
    assert again["methods"] == summary["methods"]
    with pytest.raises(
        ValueError, match="records.jsonl: this folder holds an evaluation with other settings"
    ):
        evaluate_registration(
            eval_config(synthetic_mini, pairs_dir, tmp_path / "run", methods, "robustness=false")
        )
    # other methods never resume a journal: its tables would show methods on different pair sets
    with pytest.raises(ValueError, match="other settings"):
        evaluate_registration(
            eval_config(
                synthetic_mini, pairs_dir, tmp_path / "run", "methods=[icp_identity]", "robustness=true"
            )
        )
    # make demo's fixed folder: the earlier evaluation is moved aside, not lost
    fresh = evaluate_registration(
        eval_config(
            synthetic_mini,
            pairs_dir,
            tmp_path / "run",
            methods,
            "robustness=false",
            "other_settings=set_aside",
        )
    )
    (previous,) = (tmp_path / "run").glob("previous-*")
    assert json.loads((previous / "summary.json").read_text())["robustness"] is True
    assert (previous / "records.jsonl").is_file() and (previous / "pairs.csv").is_file()
    assert (
        fresh["robustness"] is False and json.loads((run / "summary.json").read_text())["robustness"] is False
    )
    with pytest.raises(ValueError, match="other_settings='keep': expected 'refuse' or 'set_aside'"):
        evaluate_registration(
            eval_config(synthetic_mini, pairs_dir, tmp_path / "run", methods, "other_settings=keep")
        )
    with pytest.raises(ValueError, match=r"methods=\['sift'\]: unknown"):
        evaluate_registration(eval_config(synthetic_mini, pairs_dir, tmp_path / "other", "methods=[sift]"))


def test_the_fine_stage_needs_the_dense_entries_and_sane_settings():
    from dfgat.pipelines.register import DFGATRegistration, MatchSet
    from dfgat.weights import load_weights

    weights = load_weights()
    with pytest.raises(ValueError, match="fine_radius=-1.0 must be >= 0"):
        DFGATRegistration(weights, fine_radius=-1.0)
    for distances in ((0.3, 0.0), (), 0.3, (float("nan"),)):
        with pytest.raises(ValueError, match="fine_distances"):
            DFGATRegistration(weights, fine_distances=distances)
    with pytest.raises(ValueError, match="fine_radius=nan"):
        DFGATRegistration(weights, fine_radius=float("nan"))
    rng = np.random.default_rng(0)
    src = rng.uniform(-20, 20, (64, 3)).astype(np.float32)
    truth = np.eye(4)
    truth[:3, 3] = [1.0, 2.0, 0.0]
    ref = apply(truth, src.astype(np.float64)).astype(np.float32)
    log_assignment = np.full((65, 65), -20.0)
    log_assignment[np.arange(64), np.arange(64)] = 0.0  # a confident, correct diagonal
    pairs = np.stack([np.arange(64), np.arange(64)], axis=1)
    matches = MatchSet(src, ref, pairs, np.ones(64), pairs, np.ones(64), log_assignment)
    keypoints_only = {"candidates": "matcher"}
    with pytest.raises(ValueError, match="the fine stage need the described scans"):
        DFGATRegistration(weights, **keypoints_only).pose(matches)
    with pytest.raises(ValueError, match="dense candidates and the fine stage need the described scans"):
        DFGATRegistration(weights, candidates="dense", fine_radius=0.0).pose(matches)
    hopeless = MatchSet(src, ref[::-1].copy(), pairs[:2], np.ones(2), pairs[:2], np.ones(2), log_assignment)
    with pytest.raises(ValueError, match="the fine stage need the described scans"):
        # refused whatever the pair, not only when it registers
        DFGATRegistration(weights, **keypoints_only).pose(hopeless)
    coarse = DFGATRegistration(weights, fine_radius=0.0, **keypoints_only).pose(matches)
    assert np.allclose(coarse.transformation, truth, atol=1e-4) and "fine" not in coarse.timings
    assert coarse.num_inliers == coarse.num_candidates == 64


@pytest.mark.skipif(not REAL.is_dir(), reason="../shared/data/real/hdl64 is not present")
def test_registration_is_identical_on_repeat_and_across_thread_counts(tmp_path):
    import torch

    from dfgat.data.io import read_points
    from dfgat.pipelines.register import DFGATRegistration
    from dfgat.weights import load_weights

    source, target, _ = turned_real_pair(tmp_path)
    src, ref = np.load(source), read_points(target).xyz
    pipeline = DFGATRegistration(load_weights())
    threads = torch.get_num_threads()
    try:
        poses = {}
        for count in (1, 2, 1):
            torch.set_num_threads(count)
            poses.setdefault(count, []).append(pipeline.register(src, ref)[0].transformation)
    finally:
        torch.set_num_threads(threads)
    assert np.array_equal(poses[1][0], poses[1][1])  # bit-identical on repeat
    assert np.abs(poses[1][0] - poses[2][0]).max() < 1e-6


@pytest.mark.skipif(not REAL.is_dir(), reason="../shared/data/real/hdl64 is not present")
def test_deterministic_icp_gives_the_same_pose_bit_for_bit_on_repeat_and_across_thread_counts(
    tmp_path, capsys
):
    import torch

    from dfgat.data.io import read_points
    from dfgat.geometry.registration import deterministic_point_to_plane_icp, icp

    threads = torch.get_num_threads()
    source, target = REAL / "000001.bin", REAL / "000000.bin"
    poses = []
    try:
        for run, count in enumerate((1, 2, 1)):
            out = tmp_path / f"run{run}" / "pose"
            argv = [
                str(source),
                str(target),
                "--icp",
                "--deterministic",
                "--threads",
                str(count),
                "--out",
                str(out),
            ]
            assert register_main(argv) == 0, capsys.readouterr().err
            poses.append(np.load(out.with_suffix(".npy")))
    finally:
        torch.set_num_threads(threads)
    assert all(np.array_equal(poses[0], pose) for pose in poses[1:])  # bit for bit
    # the same refinement as Open3D's point-to-plane ICP, to well under a centimetre
    src, ref = read_points(source).xyz, read_points(target).xyz
    start = poses[0]
    ours = deterministic_point_to_plane_icp(src, ref, start, 0.6, 50, 0.5).transformation
    theirs = icp(src, ref, start, 0.6, 50, 0.5, method="point_to_plane").transformation
    assert np.abs(ours[:3, 3] - theirs[:3, 3]).max() < 5e-3
    assert np.abs(ours[:3, :3] - theirs[:3, :3]).max() < 1e-4
    # a start pose off by float32 last bits gives the same pose: the start is rounded first
    nudged = start.copy()
    nudged[:3, 3] += 3e-10
    assert np.array_equal(
        deterministic_point_to_plane_icp(src, ref, nudged, 0.6, 50, 0.5).transformation, ours
    )
    assert register_main([str(source), str(target), "--deterministic"]) == 2
    assert "give --icp too" in capsys.readouterr().err


def test_an_export_that_fails_midway_leaves_the_earlier_bundle_whole(tmp_path, monkeypatch):
    """A full disk (or a kill) while the bundle is written: the earlier file at `out` is kept as it
    was and no temporary is left beside it."""
    write_tiny_checkpoints(tmp_path, match_threshold=0.2)
    out = export_weights(tmp_path / "backbone.pt", tmp_path / "matcher.ckpt", tmp_path / "bundle.pt")
    before = out.read_bytes()

    def full_disk(obj, handle, *args, **kwargs):
        handle.write(b"half a bundle")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(torch, "save", full_disk)
    with pytest.raises(OSError, match=r"bundle\.pt"):
        export_weights(tmp_path / "backbone.pt", tmp_path / "matcher.ckpt", out)
    assert out.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []


def test_on_a_full_disk_the_outputs_keep_their_earlier_files_whole(tmp_path):
    """A 64 KiB tmpfs filled near full: dfgat-register's --out files, a PNG and a weights export each
    leave the complete earlier file (never a partial or 0-byte one) and no temporary."""
    from dfgat.cli.register import write_transform
    from dfgat.viz.matches import write_png
    from helpers.full_disk import files_on, fill, small_disk

    write_tiny_checkpoints(tmp_path, match_threshold=0.2)
    bundle_size = (
        export_weights(tmp_path / "backbone.pt", tmp_path / "matcher.ckpt", tmp_path / "b.pt").stat().st_size
    )
    with small_disk(tmp_path / "disk", size_kib=max(64, 2 * bundle_size // 1024 + 64)) as disk:
        poses = [disk / "pose.txt", disk / "pose.npy", disk / "pose.kitti.txt"]
        write_transform(poses, np.eye(4))
        write_png(disk / "matches.png", np.zeros((64, 64, 3), dtype=np.uint8))
        export_weights(tmp_path / "backbone.pt", tmp_path / "matcher.ckpt", disk / "bundle.pt")
        before = files_on(disk)
        fill(disk, leave_bytes=512)
        moved = np.eye(4)
        moved[:3, 3] = [1.0, 2.0, 3.0]
        with pytest.raises(OSError):
            write_transform(poses, moved)
        with pytest.raises(OSError):
            write_png(disk / "matches.png", np.full((256, 256, 3), 7, dtype=np.uint8))
        with pytest.raises(OSError):
            export_weights(tmp_path / "backbone.pt", tmp_path / "matcher.ckpt", disk / "bundle.pt")
        assert files_on(disk) == before
        assert not [p.name for p in disk.iterdir() if p.name.startswith(".")]
