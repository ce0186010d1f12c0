"""Training pairs: augmentation keeps the ground truth consistent, batches stack unequal clouds."""

import numpy as np
import torch
from scipy.spatial import cKDTree

from dfgat.data.datasets import KittiPairDataset, collate_pairs
from dfgat.data.kitti import KittiOdometry
from dfgat.data.pairs import Pair
from dfgat.data.transforms import PairAugmentation
from dfgat.geometry.se3 import apply
from helpers.kitti_layout import straight_drive, write_sequence


def make_dataset(tmp_path, augmentation, seed=None):
    world = np.random.default_rng(0).uniform([-40, -40, -2], [60, 60, 8], size=(30000, 3))
    write_sequence(tmp_path, 0, world, straight_drive(8, step=1.2))
    sequence = KittiOdometry(tmp_path)[0]
    pairs = [Pair(0, i + 3, i, 3.6, sequence.relative_transform(i, i + 3)) for i in range(4)]
    # voxel 0: keep every point, so a correct transform maps points exactly onto their twins
    return KittiPairDataset(
        tmp_path, pairs, voxel_size=0.0, augmentation=augmentation, augmentation_seed=seed
    )


def residual(item) -> float:
    mapped = apply(item["transform"].double().numpy(), item["src_xyz"].double().numpy())
    return float(np.median(cKDTree(item["ref_xyz"].numpy()).query(mapped)[0]))


def test_augmented_pairs_keep_their_ground_truth(tmp_path):
    augmentation = PairAugmentation(yaw_range_deg=180, roll_pitch_range_deg=2, jitter_std=0.0)
    dataset = make_dataset(tmp_path, augmentation)
    plain = make_dataset(tmp_path, None)
    torch.manual_seed(0)
    for index in range(len(dataset)):
        item, original = dataset[index], plain[index]
        assert residual(item) < 1e-3
        # the clouds really were turned: the augmented transform differs from the recorded one
        assert not torch.allclose(item["transform"], original["transform"], atol=1e-2)
        assert residual(original) < 1e-3


def test_wrong_ground_truth_is_caught_by_the_residual(tmp_path):
    item = make_dataset(tmp_path, None)[0]
    item["transform"][0, 3] += 0.5
    assert residual(item) > 0.1


def test_evaluation_rotations_repeat_with_a_seed(tmp_path):
    turn = PairAugmentation(yaw_range_deg=180, roll_pitch_range_deg=0, jitter_std=0.0, rotate_ref=False)
    first, second = make_dataset(tmp_path, turn, seed=3), make_dataset(tmp_path, turn, seed=3)
    for index in range(2):
        torch.testing.assert_close(first[index]["transform"], second[index]["transform"])
        torch.testing.assert_close(first[index]["ref_xyz"], make_dataset(tmp_path, None)[index]["ref_xyz"])


def test_collate_stacks_unequal_clouds(tmp_path):
    dataset = make_dataset(tmp_path, None)
    items = [dataset[0], dataset[2]]
    batch = collate_pairs(items)
    assert batch["src_lengths"].tolist() == [len(items[0]["src_xyz"]), len(items[1]["src_xyz"])]
    assert batch["src_points"].shape == (int(batch["src_lengths"].sum()), 3)
    torch.testing.assert_close(batch["src_points"][: len(items[0]["src_xyz"])], items[0]["src_xyz"])
    assert batch["transform"].shape == (2, 4, 4)
    assert batch["ref_frame"].tolist() == [0, 2] and batch["src_frame"].tolist() == [3, 5]


def test_dropout_and_range_cuts_are_seeded_and_keep_the_ground_truth(tmp_path):
    """A short drive's augmentation (issue 29): the same seed gives the same thinned pairs, another
    seed other ones; what is left still maps onto its twin under the augmented transform; without the
    new settings the random stream (and so every earlier run) is unchanged."""
    thinning = PairAugmentation(jitter_std=0.0, dropout=[0.2, 0.5], range_cut_quantile=[0.6, 0.9])
    first, again, other = (make_dataset(tmp_path, thinning, seed=seed) for seed in (5, 5, 6))
    full = make_dataset(tmp_path, PairAugmentation(jitter_std=0.0), seed=5)
    for index in range(3):
        a, b, c, plain = first[index], again[index], other[index], full[index]
        torch.testing.assert_close(a["src_xyz"], b["src_xyz"])
        torch.testing.assert_close(a["ref_xyz"], b["ref_xyz"])
        assert a["src_xyz"].shape != c["src_xyz"].shape
        # thinned: at most 80 % of the points kept and 90 % of the range; the turn is the one without
        assert len(a["src_xyz"]) <= 0.8 * len(plain["src_xyz"])
        assert a["src_xyz"].norm(dim=1).max() < plain["src_xyz"].norm(dim=1).max()
        torch.testing.assert_close(a["transform"], plain["transform"])
        # every kept source point lands on its twin among the unthinned reference points
        mapped = apply(a["transform"].double().numpy(), a["src_xyz"].double().numpy())
        assert np.median(cKDTree(plain["ref_xyz"].numpy()).query(mapped)[0]) < 1e-3


def test_bad_thinning_settings_are_refused_by_name():
    import pytest

    with pytest.raises(ValueError, match=r"augmentation dropout \[0.5, 1.0\]"):
        PairAugmentation(dropout=[0.5, 1.0])
    with pytest.raises(ValueError, match=r"range_cut_quantile \[0.0, 1.0\]"):
        PairAugmentation(range_cut_quantile=[0.0, 1.0])
