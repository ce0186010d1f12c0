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


AUGMENTATION = {"yaw_range_deg": 180.0, "roll_pitch_range_deg": 2.0, "jitter_std": 0.01}


def test_a_run_resumed_at_an_epoch_end_repeats_the_uninterrupted_run_bit_for_bit(tmp_path):
    """epoch_seed: each epoch's pair order and augmentation from [seed, epoch], so a training killed
    after epoch 1 and resumed from its last.ckpt ends with the same weights as one never stopped."""
    datamodule = tiny_pair_datamodule(tmp_path, PROTOCOL, epoch_seed=3, augmentation=AUGMENTATION)
    straight = make_trainer(tmp_path / "straight", epochs=2)
    straight.fit(make_module(), datamodule=datamodule)

    first = make_trainer(tmp_path / "chunks", epochs=1)
    chunked = tiny_pair_datamodule(tmp_path / "b", PROTOCOL, epoch_seed=3, augmentation=AUGMENTATION)
    first.fit(make_module(), datamodule=chunked)
    second = make_trainer(tmp_path / "chunks", epochs=2)
    resumed = make_module()
    second.fit(
        resumed,
        datamodule=tiny_pair_datamodule(tmp_path / "b", PROTOCOL, epoch_seed=3, augmentation=AUGMENTATION),
        ckpt_path=tmp_path / "chunks" / "ck" / "last.ckpt",
    )
    assert second.global_step == straight.global_step == 4
    uninterrupted = straight.lightning_module.state_dict()
    for name, value in resumed.state_dict().items():
        assert torch.equal(value, uninterrupted[name]), name

    # and the seed matters: another epoch_seed trains other weights
    other = make_trainer(tmp_path / "other", epochs=2)
    other.fit(
        make_module(),
        datamodule=tiny_pair_datamodule(tmp_path / "c", PROTOCOL, epoch_seed=4, augmentation=AUGMENTATION),
    )
    assert any(
        not torch.equal(value, uninterrupted[name])
        for name, value in other.lightning_module.state_dict().items()
    )


def test_max_eval_pairs_thins_validation_evenly_and_leaves_training_whole(tmp_path):
    full = tiny_pair_datamodule(tmp_path / "a", PROTOCOL, num_frames=30)
    thinned = tiny_pair_datamodule(tmp_path / "b", PROTOCOL, num_frames=30, max_eval_pairs=3)
    val = full._dataset("val").pairs
    assert len(val) >= 6
    middle = round((len(val) - 1) / 2)
    ids = [(p.sequence, p.src_frame, p.ref_frame) for p in thinned._dataset("val").pairs]
    assert ids == [(p.sequence, p.src_frame, p.ref_frame) for p in (val[0], val[middle], val[-1])]
    assert len(thinned._dataset("train")) == len(full._dataset("train"))
    with pytest.raises(ValueError, match="max_eval_pairs=0"):
        tiny_pair_datamodule(tmp_path / "c", PROTOCOL, max_eval_pairs=0)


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
