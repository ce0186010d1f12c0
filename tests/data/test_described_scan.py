"""The described scan inference passes around: no cache fields, its padded batch, and an inference
path that imports none of the training data modules."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import numpy as np
import torch

from dfgat.data.described_scan import DescribedScan, keypoint_tensors, pad_clouds


def described(count: int, seed: int = 0) -> DescribedScan:
    rng = np.random.default_rng(seed)
    return DescribedScan(
        xyz=rng.normal(size=(count, 3)).astype(np.float32),
        scores=rng.uniform(size=count).astype(np.float32),
        descriptors=rng.normal(size=(count, 8)).astype(np.float32),
        fpfh=rng.uniform(size=(count, 33)).astype(np.float32),
        patches=rng.normal(size=(count, 4, 3)).astype(np.float32),
        global_feature=rng.normal(size=16).astype(np.float32),
    )


def test_a_described_scan_holds_no_cache_fields():
    names = {field.name for field in dataclasses.fields(DescribedScan)}
    assert not names & {"sequence", "frame", "heading", "rotation"}


def test_the_best_scored_keypoints_are_kept_in_order_and_padded_with_a_mask():
    scan = described(6)
    tensors = keypoint_tensors(scan, 4)
    kept = np.sort(np.argsort(-scan.scores, kind="stable")[:4])
    np.testing.assert_array_equal(tensors["xyz"].numpy(), scan.xyz[kept])
    batch = pad_clouds([tensors, keypoint_tensors(described(2, seed=1), 4)], 4)
    assert batch["xyz"].shape == (2, 4, 3) and batch["patches"].shape == (2, 4, 4, 3)
    assert batch["global_feature"].shape == (2, 16)
    assert batch["mask"].tolist() == [[True] * 4, [True, True, False, False]]
    assert torch.count_nonzero(batch["descriptors"][1, 2:]) == 0


def test_inference_imports_no_training_data_module():
    """dfgat-register's path: the described scan and its batch, never the cache, its dataset or a
    training collate."""
    probe = (
        "import sys, dfgat.pipelines.register; "
        "print(' '.join(sorted(m for m in sys.modules if m.startswith('dfgat.data'))))"
    )
    loaded = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    assert loaded.stdout.split() == ["dfgat.data", "dfgat.data.described_scan"]
