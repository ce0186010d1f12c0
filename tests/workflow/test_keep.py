"""The guarded fine-tune (dfgat.workflow.keep): a network is kept only when it registers more of the
drive's val pairs than the bundle it started from, a matcher that abstains never, and what is not
kept is handed on byte for byte; the recipe's last line and its report say which and why."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import OmegaConf, open_dict

from dfgat.data.kitti import KittiOdometry
from dfgat.weights import DEFAULT_WEIGHTS, load_weights
from dfgat.workflow.keep import (
    ValFigures,
    chance_of_gain,
    choose_refinement,
    decide,
    decide_refinement,
    keep_better,
    kept_summary,
    read_val_figures,
    read_verdict,
    verdict_path,
)
from helpers.configs import compose_config


def figures(registered: range | list[int], pairs: int = 20, f1: float = 10.0) -> ValFigures:
    """Val figures of a network that registered the listed pairs (by source frame) of `pairs`."""
    done = frozenset((0, frame, frame + 1) for frame in registered)
    return ValFigures(100.0 * len(done) / pairs, f1, pairs, done)


def test_a_gain_must_be_more_than_chance():
    """Pair by pair: one more pair of 4 (the real indoor drive's val part) is a coin's toss; 5 gained
    and none lost is kept; gains cancelled by losses are not; a matcher that abstains never."""
    assert chance_of_gain(1, 0) == 0.5 and chance_of_gain(0, 0) == 1.0
    assert chance_of_gain(5, 0) == pytest.approx(1 / 32) and chance_of_gain(6, 1) == pytest.approx(8 / 128)
    kept, reason = decide("backbone", figures(range(3), pairs=4), figures(range(4), pairs=4))
    assert not kept and reason == (
        "no clear gain on val: val success 75.0 -> 100.0 % (1 pair gained, 0 lost, chance 0.50)"
    )
    assert decide("backbone", figures(range(10)), figures(range(15))) == (
        True,
        "val success 50.0 -> 75.0 % (5 pairs gained, 0 lost, chance 0.03)",
    )
    # the same success, other pairs: as many lost as gained
    assert not decide("backbone", figures(range(10)), figures(range(5, 15)))[0]
    assert not decide("matcher", figures(range(10)), figures(range(18), f1=0.0))[0]
    assert (
        "abstains (val F1 nan %)" in decide("matcher", figures(range(10)), figures(range(18), f1=math.nan))[1]
    )
    assert decide("matcher", figures(range(10)), figures(range(18), f1=3.0))[0]
    with pytest.raises(ValueError, match="network='encoder'"):
        decide("encoder", figures(range(1)), figures(range(1)))


def folder_drive(synthetic_mini: Path, root: Path) -> Path:
    """A scan folder of one synthetic sequence's first 9 scans with its ground-truth pairs (0, 4), (4, 8),
    (2, 6): what the fine-tune's val part is, evaluated like a user's drive."""
    sequence = KittiOdometry(synthetic_mini)[0]
    (root / "velodyne").mkdir(parents=True)
    for frame in range(9):
        np.save(root / "velodyne" / f"{frame:06d}.npy", sequence.read_scan(frame).xyz.astype(np.float32))
    rows = [
        {"i": i, "j": j, "fitness": 0.9, "T_i_j": sequence.relative_transform(i, j)[:3].reshape(-1).tolist()}
        for i, j in ((0, 4), (4, 8), (2, 6))
    ]
    (root / "pairs.jsonl").write_text("\n".join(json.dumps(row) for row in rows) + "\n")
    return root


def evaluate_on(drive: Path, out: Path, weights: Path) -> Path:
    """dfgat-eval of `weights` on the drive, DFGAT's full default only, sources at random headings."""
    from dfgat.workflow.evaluation import evaluate_registration

    cfg = compose_config(
        "eval",
        ["data=folder", f"data.root={drive}", "robustness=true", "methods=[dfgat]", f"weights={weights}"],
    )
    with open_dict(cfg):
        cfg.hydra.runtime.output_dir = str(out)
        cfg.hydra.job.num = 0
    HydraConfig.instance().set_config(cfg)
    evaluate_registration(cfg)
    return out


def scrambled_bundle(out: Path) -> Path:
    """The shipped bundle with its backbone's weights shuffled within each tensor: a fine-tune gone
    wrong, as a real network (its configs, shapes and format intact)."""
    bundle = torch.load(DEFAULT_WEIGHTS, weights_only=True)
    generator = torch.Generator().manual_seed(0)
    for key, value in bundle["backbone_state"].items():
        if value.is_floating_point() and value.numel() > 1:
            order = torch.randperm(value.numel(), generator=generator)
            bundle["backbone_state"][key] = value.flatten()[order].reshape(value.shape)
    torch.save(bundle, out)
    return out


def test_a_finetune_forced_worse_keeps_the_starting_bundle_byte_for_byte(synthetic_mini, tmp_path):
    drive = folder_drive(synthetic_mini, tmp_path / "drive")
    worse = scrambled_bundle(tmp_path / "candidate.pt")
    load_weights(worse)  # a bundle that loads: only its figures can refuse it
    start_eval = evaluate_on(drive, tmp_path / "val_start", DEFAULT_WEIGHTS)
    candidate_eval = evaluate_on(drive, tmp_path / "val_candidate", worse)
    start, candidate = read_val_figures(start_eval), read_val_figures(candidate_eval)
    assert start.pairs == candidate.pairs == 3
    assert candidate.success < start.success, (start, candidate)

    out = tmp_path / "kept" / "backbone.pt"
    verdict = keep_better(
        {
            "network": "backbone",
            "start": "shipped",
            "candidate": str(worse),
            "start_eval": str(start_eval),
            "candidate_eval": str(candidate_eval),
            "out": str(out),
        }
    )
    assert verdict["kept"] == "start" and verdict["reason"].startswith("no clear gain on val")
    assert out.read_bytes() == DEFAULT_WEIGHTS.read_bytes()
    assert read_verdict(verdict_path(out)).kept_eval == str(start_eval)

    # the matcher stage starts from what the backbone stage kept: its record stands for the start
    matcher_out = tmp_path / "weights.pt"
    keep_better(
        {
            "network": "matcher",
            "start": str(out),
            "candidate": str(worse),
            "start_verdict": str(verdict_path(out)),
            "candidate_eval": str(candidate_eval),
            "out": str(matcher_out),
        }
    )
    assert matcher_out.read_bytes() == DEFAULT_WEIGHTS.read_bytes()
    said = kept_summary(
        {"verdicts": [str(out), str(matcher_out)], "start_name": "shipped", "out": str(tmp_path / "kept.txt")}
    )["say"]
    assert (
        said.startswith("kept: backbone of shipped (no clear gain on val")
        and "; matcher of shipped (" in said
    )
    assert (tmp_path / "kept.txt").read_text().strip() == said


def summary_with(
    folder: Path, registered: int, f1: float | None, pairs: int = 20, refined: list[tuple[float, float]] = ()
) -> Path:
    """An evaluation folder whose dfgat row registered the first `registered` of `pairs` pairs (each
    at 30 cm and 2 deg, a failure at 50 cm and 6 deg); with `refined`, (RTE cm, RRE deg) of each
    pair's dfgat_icp row."""
    folder.mkdir(parents=True)
    matching = None if f1 is None else {"f1": f1, "precision": 0.0, "recall": 0.0}
    row = {"label": "DFGAT", "pairs": pairs, "success": 100.0 * registered / pairs, "matching": matching}
    (folder / "summary.json").write_text(json.dumps({"methods": {"dfgat": row}}))
    lines = ["method,sequence,src_frame,ref_frame,rte_cm,rre_deg,success"]
    lines += [
        f"dfgat,0,{k},{k + 1},{30 if k < registered else 50},{2 if k < registered else 6},{int(k < registered)}"
        for k in range(pairs)
    ]
    lines += [
        f"dfgat_icp,0,{k},{k + 1},{rte},{rre},{int(rte < 200 and rre < 5)}"
        for k, (rte, rre) in enumerate(refined)
    ]
    (folder / "pairs.csv").write_text("\n".join(lines) + "\n")
    return folder


def test_icp_is_recommended_only_when_it_loses_no_pair_and_is_clearly_closer(tmp_path):
    """10 val pairs, 8 registered without ICP (30 cm, 2 deg each): ICP at 5 cm and 0.2 deg on 9 of
    them, registering a failure too, is recommended; closer on 9 but one pair lost is not; closer on
    6 and farther on 4 (a coin's result) is not; an evaluation without the dfgat_icp row is refused."""
    better = [(5.0, 0.2)] * 9 + [(60.0, 7.0)]
    record = choose_refinement(
        {"eval": str(summary_with(tmp_path / "a", 8, 10.0, 10, better)), "out": str(tmp_path / "a.json")}
    )
    assert record["refine"] and record["reason"] == (
        "val success 80.0 -> 90.0 % (1 gained, 0 lost), median RRE 2.00 -> 0.20 deg, "
        "closer on 9 of 10 pairs, farther on 1, chance 0.01"
    )
    assert json.loads((tmp_path / "a.json").read_text()) == record
    # closer on 9 pairs (the two failures a little), but one registered pair lost
    loses = [(5.0, 0.2)] * 7 + [(300.0, 1.0)] + [(45.0, 5.5)] * 2
    kept, reason = decide_refinement(summary_with(tmp_path / "b", 8, 10.0, 10, loses))
    assert not kept and "(0 gained, 1 lost)" in reason and "closer on 9 of 10 pairs" in reason
    coin = [(5.0, 0.2)] * 6 + [(40.0, 3.0)] * 2 + [(60.0, 7.0)] * 2
    kept, reason = decide_refinement(summary_with(tmp_path / "c", 8, 10.0, 10, coin))
    assert not kept and reason.startswith("no clear gain on val:") and "farther on 4, chance 0.38" in reason
    with pytest.raises(ValueError, match=r"pairs.csv: needs the rows dfgat and dfgat_icp"):
        decide_refinement(summary_with(tmp_path / "d", 8, 10.0, 10))
    with pytest.raises(ValueError, match="refinement stage: needs out and eval or verdict"):
        choose_refinement({"out": str(tmp_path / "e.json")})


def test_an_abstaining_matcher_is_never_bundled_and_the_recipe_says_so_last(tmp_path, capsys):
    """The keep and kept stages as a recipe runs them: the backbone wins on val and is kept, the
    matcher registers more pairs but abstains (F1 0) and is not; the recipe's last line names both."""
    from dfgat.workflow.recipe import run_recipe

    start, candidate = tmp_path / "start.pt", tmp_path / "candidate.pt"
    start.write_bytes(b"start bundle")
    candidate.write_bytes(b"fine-tuned bundle")
    runs = tmp_path / "runs"
    summary_with(runs / "val_start", 8, 10.0)
    # the matcher stage's baseline: 14 of 20 to beat; refined by ICP it lands closer on all 20
    summary_with(runs / "val_backbone", 14, 12.0, refined=[(5.0, 0.2)] * 14 + [(50.0, 5.5)] * 6)
    summary_with(runs / "val_matcher", 18, 0.0)
    recipe = OmegaConf.create(
        {
            "name": "guarded",
            "runs": str(runs),
            "steps": {
                "keep_backbone": {
                    "stage": "keep",
                    "network": "backbone",
                    "start": str(start),
                    "candidate": str(candidate),
                    "start_eval": str(runs / "val_start"),
                    "candidate_eval": str(runs / "val_backbone"),
                    "out": str(runs / "kept" / "backbone.pt"),
                },
                "keep_matcher": {
                    "stage": "keep",
                    "network": "matcher",
                    "start": str(runs / "kept" / "backbone.pt"),
                    "candidate": str(tmp_path / "abstaining.pt"),
                    "start_verdict": str(runs / "kept" / "backbone.json"),
                    "candidate_eval": str(runs / "val_matcher"),
                    "out": str(runs / "weights.pt"),
                },
                "refinement": {
                    "stage": "refinement",
                    "verdict": str(runs / "weights.json"),
                    "out": str(runs / "refinement.json"),
                },
                "kept": {
                    "stage": "kept",
                    "verdicts": [str(runs / "kept" / "backbone.pt"), str(runs / "weights.pt")],
                    "refinement": str(runs / "refinement.json"),
                    "start_name": "start.pt",
                },
            },
        }
    )
    (tmp_path / "abstaining.pt").write_bytes(b"a matcher that abstains")
    run_recipe(recipe, config_dir=str(tmp_path))
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[-1] == (
        "[guarded] kept: backbone fine-tuned (val success 40.0 -> 70.0 % (6 pairs gained, 0 lost, "
        "chance 0.02)); matcher of start.pt (the fine-tuned matcher abstains (val F1 0.0 %)); pose refined "
        "by ICP (dfgat-register --icp; val success 70.0 -> 70.0 % (0 gained, 0 lost), median RRE 2.00 -> "
        "0.20 deg, closer on 20 of 20 pairs, farther on 0, chance 0.00)"
    )
    assert (runs / "weights.pt").read_bytes() == b"fine-tuned bundle"  # the kept backbone's bundle
    assert json.loads((runs / "weights.json").read_text())["kept"] == "start"


def test_a_keep_step_without_its_evaluations_is_refused_by_name(tmp_path):
    with pytest.raises(ValueError, match="keep stage: needs candidate_eval, start_eval or start_verdict"):
        keep_better({"network": "matcher", "start": "a.pt", "candidate": "b.pt", "out": "c.pt"})
    with pytest.raises(ValueError, match=r"summary.json: no readable evaluation summary"):
        read_val_figures(tmp_path)
