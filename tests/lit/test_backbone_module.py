"""BackboneModule end to end on a tiny network: fit, validate by registration, checkpoint, resume."""

import lightning as L
import pytest
import torch

from dfgat.lit.backbone_module import BackboneModule
from dfgat.losses.descriptor import CircleLoss, DescriptorDetectionLoss
from dfgat.models.backbone import KPConvBackbone
from dfgat.weights import load_backbone
from helpers.kitti_layout import TINY_PROTOCOL as PROTOCOL
from helpers.kitti_layout import tiny_pair_datamodule
from helpers.paths import SHARED_REAL


def make_module() -> BackboneModule:
    torch.manual_seed(0)
    backbone = KPConvBackbone(base_channels=8, num_levels=3, descriptor_dim=16, max_neighbors=24)
    return BackboneModule(
        backbone,
        DescriptorDetectionLoss(CircleLoss(safe_radius=1.0)),
        optimizer=lambda params: torch.optim.Adam(params, lr=1e-3),
        num_keypoints=64,
        ransac_iterations=2000,
    )


def make_trainer(tmp_path, epochs: int) -> L.Trainer:
    return L.Trainer(
        default_root_dir=tmp_path,
        max_epochs=epochs,
        limit_train_batches=2,
        limit_val_batches=1,
        accelerator="cpu",
        logger=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        num_sanity_val_steps=0,
        callbacks=[L.pytorch.callbacks.ModelCheckpoint(dirpath=tmp_path / "ck", save_last=True)],
    )


def test_fit_validate_checkpoint_and_resume(tmp_path):
    datamodule = tiny_pair_datamodule(tmp_path, PROTOCOL)
    trainer = make_trainer(tmp_path, epochs=1)
    trainer.fit(make_module(), datamodule=datamodule)
    metrics = trainer.callback_metrics
    for key in ("train/loss", "val/inlier_ratio", "val/feature_match_recall", "val/success", "val/rre_deg"):
        assert key in metrics and torch.isfinite(metrics[key]), key
    last = tmp_path / "ck" / "last.ckpt"
    checkpoint = torch.load(last, map_location="cpu", weights_only=True)  # safe to load: no pickled callables
    assert checkpoint["global_step"] == 2 and checkpoint["backbone_config"]["base_channels"] == 8
    assert load_backbone(last).config == checkpoint["backbone_config"]

    resumed = make_trainer(tmp_path, epochs=2)
    resumed.fit(make_module(), datamodule=datamodule, ckpt_path=last)
    assert resumed.global_step == 4 and resumed.current_epoch == 2


CITY = SHARED_REAL / "dev" / "kitti_raw_city_2"


@pytest.mark.skipif(not CITY.is_dir(), reason="../shared/data/real/dev is not beside the checkout")
def test_real_pairs_validation_puts_real_figures_in_the_training_log(tmp_path):
    """Issue 12's model selection: real pairs registered by the backbone being trained, logged beside
    the synthetic validation. A trained backbone registers the pairs, an untrained one does not."""
    from dfgat.lit.callbacks import RealPairsValidation
    from dfgat.weights import load_weights

    callback = RealPairsValidation(CITY, max_pairs_per_set=2)
    shipped = load_weights().backbone
    trained = callback.evaluate(shipped)
    torch.manual_seed(0)
    untrained = callback.evaluate(KPConvBackbone(**shipped.config).eval())
    assert trained["real/success"] == 100.0 and untrained["real/success"] < 100.0
    assert trained["real/repeatability"] > untrained["real/repeatability"]

    # in a fit: logged at validation; a missing folder is skipped, not an error
    datamodule = tiny_pair_datamodule(tmp_path, PROTOCOL)
    for root, logged in ((CITY, True), (tmp_path / "no_such_drives", False)):
        trainer = make_trainer(tmp_path, epochs=1)
        trainer.callbacks.append(RealPairsValidation(root, max_pairs_per_set=1, ransac_iterations=2000))
        trainer.fit(make_module(), datamodule=datamodule)
        assert ("real/success" in trainer.callback_metrics) is logged
        assert "val/success" in trainer.callback_metrics
