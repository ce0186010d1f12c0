"""The one evaluation runner: dfgat-eval and training's real-pairs validation read and turn the same
pairs, and a method that cannot run is left out by its own answer."""

import csv
import json
import logging
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import open_dict

from dfgat.eval.methods import METHOD_CLASSES, BenchmarkMethod, MethodInputs, PairContext, register_method
from dfgat.eval.pairs import random_heading
from dfgat.eval.records import PairRecord
from dfgat.eval.runner import runnable_methods
from dfgat.geometry.se3 import apply, make_transform, rotation_about_axes
from dfgat.lit.callbacks import RealPairsValidation
from dfgat.metrics.registration import transform_errors
from dfgat.models.backbone import KPConvBackbone
from dfgat.pipelines.poses import RegistrationResult
from helpers.configs import compose_config

SEED = 3


@pytest.fixture
def registry():
    """The registry, put back as it was after the test (a toy method must not leak into others)."""
    before = dict(METHOD_CLASSES)
    yield METHOD_CLASSES
    METHOD_CLASSES.clear()
    METHOD_CLASSES.update(before)


def drives(root: Path) -> Path:
    """Two drives of three scans each (one random street seen from three poses), pairs 0-1 and 0-2."""
    rng = np.random.default_rng(0)
    for index, name in enumerate(("drive_a", "drive_b")):
        world = rng.uniform(-20, 20, size=(3000, 3)) * np.array([1.0, 1.0, 0.1])
        poses = [
            make_transform(
                rotation_about_axes(0, 0, np.radians(5.0 * k + index)), np.array([2.0 * k, 0.3, 0])
            )
            for k in range(3)
        ]
        (root / name / "velodyne").mkdir(parents=True)
        for k, pose in enumerate(poses):
            np.save(
                root / name / "velodyne" / f"{k:06d}.npy",
                apply(np.linalg.inv(pose), world).astype(np.float32),
            )
        rows = [
            {
                "i": 0,
                "j": j,
                "fitness": 0.9,
                "T_i_j": (np.linalg.inv(poses[0]) @ poses[j])[:3].reshape(-1).tolist(),
            }
            for j in (1, 2)
        ]
        (root / name / "pairs.jsonl").write_text("\n".join(json.dumps(row) for row in rows))
    return root


def register_recorder(seen: list) -> None:
    """A method `toy_seen` that keeps what dfgat-eval handed it and returns the identity."""

    @register_method
    class Seen(BenchmarkMethod):
        labels = {"toy_seen": "Seen (toy)"}

        def run(self, pair: PairContext) -> list[PairRecord]:
            seen.append((pair.ids, pair.src_scan.copy(), pair.ref_scan.copy(), pair.transform_gt.copy()))
            return [pair.record("toy_seen", RegistrationResult(np.eye(4), 0.0, 0.0, 0))]


def dfgat_eval(root: Path, output_dir: Path, *overrides: str) -> dict:
    from dfgat.workflow.evaluation import evaluate_registration

    cfg = compose_config("eval", ["data=folder", f"data.root={root}", "data.min_fitness=0.3", *overrides])
    with open_dict(cfg):
        cfg.hydra.runtime.output_dir = str(output_dir)
        cfg.hydra.job.num = 0
    HydraConfig.instance().set_config(cfg)
    return evaluate_registration(cfg)


def test_real_pairs_validation_turns_the_same_pairs_as_dfgat_eval(registry, tmp_path):
    """Issue 23: the training log's real/* robustness figures and dfgat-eval robustness=true are one
    test; the same seed gives the same turned source scans and ground truths."""
    root = drives(tmp_path / "sets")
    seen: list = []
    register_recorder(seen)
    dfgat_eval(root, tmp_path / "run", "methods=[toy_seen]", "robustness=true", f"seed={SEED}")

    callback = RealPairsValidation(root, max_pairs_per_set=None, min_fitness=0.3, robustness=True, seed=SEED)
    validated = list(callback.benchmark_pairs())
    assert [p.ids for p in validated] == [ids for ids, *_ in seen] and len(seen) == 4
    dataset = callback._pairs()
    for pair, listed, (_, src, ref, truth) in zip(validated, dataset.pairs(), seen):
        assert np.array_equal(pair.src, src) and np.array_equal(pair.ref, ref)
        assert np.array_equal(pair.transform, truth)
        # a real turn (not the identity), dfgat-eval's generator, and the ground truth follows it
        assert np.array_equal(pair.turn, random_heading(SEED, pair.ids[0], pair.ids[1]))
        assert transform_errors(pair.turn, np.eye(4))[1] > 1.0
        raw = dataset[pair.ids[0]].read_scan(pair.ids[1]).xyz
        turned_into_ref = apply(pair.transform, pair.src.astype(np.float64))
        assert np.allclose(turned_into_ref, apply(listed.transform, raw.astype(np.float64)), atol=1e-4)
    other = RealPairsValidation(root, max_pairs_per_set=None, robustness=True, seed=SEED + 1)
    assert not np.allclose(next(iter(other.benchmark_pairs())).turn, validated[0].turn)

    # the callback's figures come out of the same loop: a tiny untrained backbone on those pairs
    torch.manual_seed(0)
    backbone = KPConvBackbone(base_channels=8, num_levels=2, descriptor_dim=8).eval()
    small = RealPairsValidation(root, max_pairs_per_set=1, num_keypoints=32, ransac_iterations=200, seed=SEED)
    figures = small.evaluate(backbone)
    assert set(figures) == {"real/success", "real/repeatability", "real/inlier_ratio"}
    assert 0.0 <= figures["real/success"] <= 100.0 and 0.0 <= figures["real/repeatability"] <= 100.0


def test_a_method_that_cannot_run_is_left_out_by_its_own_answer(registry, tmp_path, caplog, monkeypatch):
    seen: list = []
    register_recorder(seen)

    @register_method
    class NeedsAPackage(BenchmarkMethod):
        labels = {"toy_missing": "Missing (toy)"}

        @classmethod
        def cannot_run(cls, inputs: MethodInputs) -> str | None:
            return "needs the toy package, which is not installed"

        def run(self, pair: PairContext) -> list[PairRecord]:
            raise AssertionError("never run")

    root = drives(tmp_path / "sets")
    with caplog.at_level(logging.WARNING):
        summary = dfgat_eval(root, tmp_path / "run", "methods=[toy_missing,toy_seen]")
    assert "method toy_missing skipped: needs the toy package, which is not installed" in caplog.text
    assert list(summary["methods"]) == ["toy_seen"] and len(seen) == 4
    with open(tmp_path / "run" / "pairs.csv") as handle:
        assert {row["method"] for row in csv.DictReader(handle)} == {"toy_seen"}

    # the built-in ones answer for themselves too: a pipeline not given, a package not installed
    import dfgat.eval.methods.kiss_matcher as kiss

    monkeypatch.setattr(kiss, "kiss_matcher_available", lambda: False)
    wanted = ["icp_identity", "kiss_matcher", "keypoints_ransac", "dense_robin", "mdgat", "dfgat"]
    kept, skipped = runnable_methods(wanted, MethodInputs(frozenset({"dfgat"}), keypoints=True))
    assert kept == ["icp_identity", "keypoints_ransac", "dfgat"]
    assert set(skipped) == {"kiss_matcher", "dense_robin", "mdgat"}
    assert "pip install kiss-matcher" in skipped["dense_robin"] and "mdgat_ckpt" in skipped["mdgat"]
    kept, skipped = runnable_methods(["icp_identity", "keypoints_ransac"], MethodInputs())
    assert kept == ["icp_identity"] and "keypoints" in skipped["keypoints_ransac"]
    with pytest.raises(ValueError, match=r"methods=\['sift'\]: unknown"):
        runnable_methods(["sift"], MethodInputs())


def test_random_headings_cover_the_whole_circle():
    """The robustness turn's yaw is uniform over +/-180 degrees (a loop closure can face any way):
    about a ninth of the turns lie beyond +/-160 degrees, and some beyond +/-175."""
    yaws = np.array(
        [
            np.degrees(np.arctan2(r[1, 0], r[0, 0]))
            for r in (random_heading(0, 8, frame) for frame in range(900))
        ]
    )
    beyond_160 = float(np.mean(np.abs(yaws) > 160.0))
    assert 0.06 < beyond_160 < 0.17, beyond_160
    assert np.abs(yaws).max() > 175.0
    assert abs(float(np.mean(yaws > 0)) - 0.5) < 0.06


def test_methods_in_another_order_resume_the_same_journal(registry, tmp_path):
    """Issue 25, item 7: the benchmark runs its methods in the registry's order whatever order they
    are given in, so the journal keys them as a set; a finished run is read back, not computed again,
    also from a journal that stored them in the order they were given."""
    root = drives(tmp_path / "sets")
    seen: list = []
    register_recorder(seen)
    first = dfgat_eval(root, tmp_path / "run", "methods=[toy_seen,icp_identity]")
    assert len(seen) == 4
    journal = tmp_path / "run" / "records.jsonl"
    header, *records = journal.read_text().splitlines(keepends=True)
    assert json.loads(header)["key"]["methods"] == ["icp_identity", "toy_seen"]
    older = json.loads(header)
    older["key"]["methods"] = ["toy_seen", "icp_identity"]
    journal.write_text(json.dumps(older) + "\n" + "".join(records))
    again = dfgat_eval(root, tmp_path / "run", "methods=[icp_identity,toy_seen]")
    assert len(seen) == 4 and again["methods"] == first["methods"]


def test_a_checkpoint_retrained_at_the_same_path_is_refused_not_resumed(registry, tmp_path):
    """Issue 25, item 7: checkpoints are keyed by content, so one retrained at the same path refuses
    the journal naming the file (or, with other_settings=set_aside, the stale records are moved
    aside and every pair evaluated again). A journal without the checkpoint's hash (an earlier
    dfgat's) is refused as another run's."""
    from dfgat.files.settings import SettingsMismatchError

    root = drives(tmp_path / "sets")
    seen: list = []
    register_recorder(seen)
    checkpoint = tmp_path / "matcher.ckpt"
    checkpoint.write_bytes(b"epoch 1")
    run = [root, tmp_path / "run", "methods=[toy_seen]", f"matcher_ckpt={checkpoint}"]
    dfgat_eval(*run)
    journal = tmp_path / "run" / "records.jsonl"
    assert json.loads(journal.read_text().splitlines()[0])["key"]["matcher_ckpt_sha1"]
    checkpoint.write_bytes(b"epoch 2")  # retrained: the same path, the same size
    with pytest.raises(
        SettingsMismatchError, match=rf"matcher_ckpt_sha1: .*content changed since: {checkpoint}"
    ):
        dfgat_eval(*run)
    assert len(seen) == 4
    dfgat_eval(*run, "other_settings=set_aside")
    assert len(seen) == 8 and len(list((tmp_path / "run").glob("previous-*/records.jsonl"))) == 1

    # a journal without the content hashes (an earlier dfgat's) is another key: refused, not trusted
    header, *records = journal.read_text().splitlines(keepends=True)
    earlier = json.loads(header)
    for entry in ("matcher_ckpt_sha1", "backbone_ckpt_sha1", "mdgat_ckpt_sha1", "scans"):
        del earlier["key"][entry]
    journal.write_text(json.dumps(earlier) + "\n" + "".join(records))
    with pytest.raises(SettingsMismatchError, match=r"other settings \(.*matcher_ckpt_sha1: stored None"):
        dfgat_eval(*run)
    assert len(seen) == 8
