"""Figure-3 match pictures: the drawing, the correctness check, and the callback that logs them."""

from __future__ import annotations

from pathlib import Path
from unittest import mock

import lightning as L
import numpy as np
import pytest
import torch
from hydra.utils import instantiate
from lightning.pytorch.loggers import CSVLogger, TensorBoardLogger, WandbLogger
from omegaconf import OmegaConf

from dfgat.data.pairs import PairProtocol
from dfgat.geometry.se3 import apply, invert, make_transform, rotation_about_axes
from dfgat.lit.callbacks import MatchPictureLogger
from dfgat.viz.matches import (
    CORRECT_COLOUR,
    REF_COLOUR,
    SRC_COLOUR,
    UNKNOWN_COLOUR,
    WRONG_COLOUR,
    draw_matches,
    match_correctness,
)
from helpers.configs import compose_config
from helpers.matcher import K, compose, tiny_overrides, tiny_trainer, write_fake_cache

# source -> reference: a quarter turn and a shift
TRANSFORM = make_transform(rotation_about_axes(0.0, 0.0, np.pi / 2), np.array([2.0, -1.0, 0.0]))


def pixels_of(image: np.ndarray, colour: np.ndarray) -> int:
    return int((image == colour).all(axis=-1).sum())


@pytest.fixture(scope="module")
def fake_cache(tmp_path_factory) -> tuple[Path, Path]:
    protocol = PairProtocol.from_config(
        OmegaConf.to_container(compose_config("train").protocol, resolve=True)
    )
    return write_fake_cache(tmp_path_factory.mktemp("fake_cache"), protocol)


def test_match_correctness_under_a_hand_made_transform():
    src_kp = np.array([[1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [5.0, 5.0, 1.0]])
    # T maps (x, y, z) to (-y + 2, x - 1, z)
    ref_kp = np.array([[2.0, 0.0, 0.0], [0.0, -1.0, 0.0], [-3.0, 4.0, 1.0], [2.3, 0.0, 0.0]])
    matches = np.array([[0, 0], [1, 1], [2, 2], [0, 3], [1, 0]])
    correct = match_correctness(src_kp, ref_kp, matches, TRANSFORM, radius=0.5)
    assert correct.dtype == bool and correct.tolist() == [True, True, True, True, False]
    assert match_correctness(src_kp, ref_kp, matches, TRANSFORM, radius=0.2).tolist() == [
        True,
        True,
        True,
        False,  # 0.3 m off
        False,
    ]
    assert match_correctness(src_kp, ref_kp, np.zeros((0, 2), int), TRANSFORM, 0.5).shape == (0,)


def test_draw_matches_aligns_the_source_and_colours_each_match(tmp_path):
    rng = np.random.default_rng(0)
    ref_kp = rng.uniform([-15, -15, 0], [15, 15, 2], size=(6, 3))
    src_kp = apply(invert(TRANSFORM), ref_kp)  # source keypoint i is reference keypoint i
    matches = np.array([[0, 0], [1, 1], [2, 5], [3, 4]])
    correct = match_correctness(src_kp, ref_kp, matches, TRANSFORM, 0.5)
    assert correct.tolist() == [True, True, False, False]
    # one source point that lands at x = 10, y = 0 in the reference frame: column 150, row 100
    src_cloud = apply(invert(TRANSFORM), np.array([[10.0, 0.0, 0.0]]))
    ref_cloud = np.array([[-10.0, 10.0, 0.0]])  # column 50, row 50
    path = tmp_path / "pictures" / "pair.png"
    image = draw_matches(
        src_cloud, ref_cloud, TRANSFORM, src_kp, ref_kp, matches, correct, 20.0, path, size=200
    )
    assert image.shape == (200, 200, 3) and image.dtype == np.uint8
    assert (image[100, 150] == SRC_COLOUR).all() and (image[50, 50] == REF_COLOUR).all()
    assert pixels_of(image, CORRECT_COLOUR) > 0 and pixels_of(image, WRONG_COLOUR) > 20  # two long red lines
    assert pixels_of(image, UNKNOWN_COLOUR) == 0

    import open3d as o3d

    assert np.array_equal(np.asarray(o3d.io.read_image(str(path))), image)

    unknown = draw_matches(src_cloud, ref_cloud, TRANSFORM, src_kp, ref_kp, matches, None, 20.0, size=200)
    assert pixels_of(unknown, UNKNOWN_COLOUR) > 20
    assert pixels_of(unknown, CORRECT_COLOUR) == pixels_of(unknown, WRONG_COLOUR) == 0
    # fitted to the data by default, and an empty match list is a picture of the clouds alone
    fitted = draw_matches(src_kp, ref_kp, TRANSFORM, src_kp, ref_kp, np.zeros((0, 2), int))
    assert fitted.shape == (800, 800, 3) and pixels_of(fitted, WRONG_COLOUR) == 0
    with pytest.raises(ValueError, match="correct has 1 entries for 4 matches"):
        draw_matches(src_kp, ref_kp, TRANSFORM, src_kp, ref_kp, matches, correct[:1])


class _ScriptedMatcher(torch.nn.Module):
    """Scores keypoint i of q against keypoint (i + shift) % K of s: shift 0 is the fake cache's
    ground truth (keypoint i of every entry is the same world point), any other shift is wrong."""

    def __init__(self, shift: int):
        super().__init__()
        self.shift = shift
        self.weight = torch.nn.Parameter(torch.zeros(()))

    def forward(self, q, s):
        batch, m = q["mask"].shape
        n = s["mask"].shape[1]
        log_assignment = torch.full((batch, m + 1, n + 1), -10.0) + self.weight
        rows = torch.arange(m)
        log_assignment[:, rows, (rows + self.shift) % n] = 0.0
        return log_assignment[:, :m, :n], log_assignment


def test_pictures_of_a_scripted_matcher_are_green_or_red(fake_cache):
    cfg = compose(tiny_overrides(fake_cache))
    module = instantiate(cfg.model)
    datamodule = instantiate(cfg.datamodule)
    datamodule.setup("validate")
    loader = datamodule.val_dataloader()
    batch = loader.collate_fn([loader.dataset[0]])
    right = MatchPictureLogger.render(module, _ScriptedMatcher(0), batch)
    wrong = MatchPictureLogger.render(module, _ScriptedMatcher(3), batch)
    assert right.shape == wrong.shape == (800, 800, 3)
    assert pixels_of(right, CORRECT_COLOUR) > 0 and pixels_of(right, WRONG_COLOUR) == 0
    assert pixels_of(wrong, WRONG_COLOUR) > 0 and pixels_of(wrong, CORRECT_COLOUR) == 0
    assert K == 32  # every keypoint of the val pair is matched: 32 lines


def _image_loggers(tmp_path: Path):
    tensorboard = mock.create_autospec(TensorBoardLogger, instance=True)
    wandb = mock.create_autospec(WandbLogger, instance=True)
    return CSVLogger(tmp_path, name="csv"), tensorboard, wandb


def test_callback_logs_a_picture_every_n_epochs(fake_cache, tmp_path):
    cfg = compose(tiny_overrides(fake_cache))
    L.seed_everything(0, workers=True)
    csv, tensorboard, wandb = _image_loggers(tmp_path)
    tensorboard.experiment = mock.Mock()
    trainer = tiny_trainer(
        tmp_path,
        max_epochs=2,
        num_sanity_val_steps=1,  # the sanity check draws nothing
        logger=[csv, tensorboard, wandb],
        callbacks=[MatchPictureLogger(every_n_epochs=2)],
    )
    trainer.fit(instantiate(cfg.model), datamodule=instantiate(cfg.datamodule))
    pictures = sorted((Path(csv.log_dir) / "match_pictures").glob("*.png"))
    assert [p.name for p in pictures] == ["epoch_001.png"]

    import open3d as o3d

    image = np.asarray(o3d.io.read_image(str(pictures[0])))
    assert image.shape == (800, 800, 3)
    tensorboard.experiment.add_image.assert_called_once()
    args, kwargs = tensorboard.experiment.add_image.call_args
    assert (
        args[0] == "val/match_picture" and np.array_equal(args[1], image) and args[2] == trainer.global_step
    )
    assert kwargs == {"dataformats": "HWC"}
    wandb.log_image.assert_called_once()
    assert wandb.log_image.call_args.kwargs["key"] == "val/match_picture"
    assert np.array_equal(wandb.log_image.call_args.kwargs["images"][0], image)


class _NoMatcher(L.LightningModule):
    """Learns nothing useful from keypoint batches, and has no `matcher` (like the backbone)."""

    def __init__(self):
        super().__init__()
        self.layer = torch.nn.Linear(3, 1)

    def training_step(self, batch, batch_idx):
        return self.layer(batch["src"]["xyz"]).mean() ** 2

    def validation_step(self, batch, batch_idx):
        self.log("val/score", self.layer(batch["ref"]["xyz"]).mean(), batch_size=len(batch["transform"]))

    def configure_optimizers(self):
        return torch.optim.SGD(self.parameters(), lr=0.1)


def test_callback_does_nothing_without_a_matcher(fake_cache, tmp_path):
    cfg = compose(tiny_overrides(fake_cache))
    csv, tensorboard, wandb = _image_loggers(tmp_path)
    trainer = tiny_trainer(
        tmp_path, max_epochs=1, logger=[csv, tensorboard, wandb], callbacks=[MatchPictureLogger(1)]
    )
    trainer.fit(_NoMatcher(), datamodule=instantiate(cfg.datamodule))
    assert not (Path(csv.log_dir) / "match_pictures").exists()
    tensorboard.experiment.add_image.assert_not_called()
    wandb.log_image.assert_not_called()
    with pytest.raises(ValueError, match="every_n_epochs=0"):
        MatchPictureLogger(every_n_epochs=0)
