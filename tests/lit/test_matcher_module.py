"""The matcher's configs, datamodule, LightningModule and entry points, on a tiny fake keypoint cache."""

from __future__ import annotations

import itertools
from pathlib import Path

import lightning as L
import numpy as np
import pytest
import torch
from hydra.errors import InstantiationException
from hydra.utils import instantiate
from omegaconf import OmegaConf

from dfgat.data.keypoint_cache import KeypointCache
from dfgat.data.pairs import PairProtocol
from dfgat.lit.keypoint_datamodule import KeypointPairDataModule
from dfgat.lit.matcher_module import MatcherModule
from dfgat.losses.matching import SuperGlueLoss
from dfgat.models.assignment import ground_truth_assignment, matchable_share
from dfgat.models.encoders import (
    FPFHEncoder,
)
from dfgat.models.matcher import adapt_schedule, build_matcher
from dfgat.models.sinkhorn import MASKED_LOG_VALUE
from helpers.configs import CONFIG_DIR, compose_config
from helpers.matcher import (
    ENCODERS,
    LOSSES,
    SCHEDULES,
    SHORT_FRAME,
    K,
    P,
    compose,
    first_batch_in_this_process,
    tiny_overrides,
    tiny_trainer,
    write_fake_cache,
)

CONF = Path(CONFIG_DIR)


@pytest.fixture(scope="module")
def fake_cache(tmp_path_factory) -> tuple[Path, Path]:
    protocol = PairProtocol.from_config(
        OmegaConf.to_container(compose_config("train").protocol, resolve=True)
    )
    return write_fake_cache(tmp_path_factory.mktemp("fake_cache"), protocol)


# ---------------------------------------------------------------------------------------------
# Configs


@pytest.mark.parametrize(
    ("encoder", "schedule", "loss"), list(itertools.product(ENCODERS, SCHEDULES, LOSSES))
)
def test_every_encoder_schedule_and_loss_compose_and_instantiate(encoder, schedule, loss):
    cfg = compose([f"model/encoder={encoder}", f"model/schedule={schedule}", f"model/loss={loss}"])
    model = instantiate(cfg.model)
    assert isinstance(model, MatcherModule)
    assert type(model.matcher.encoder) is ENCODERS[encoder]
    assert type(model.loss) is LOSSES[loss]
    expected = OmegaConf.load(CONF / "model" / "schedule" / f"{schedule}.yaml")
    assert [layer.topk for layer in model.matcher.gnn.self_layers] == list(expected.self_k)
    assert [layer.topk for layer in model.matcher.gnn.cross_layers] == list(expected.cross_k)
    assert model.matcher.width == 128 and model.hparams.schedule["name"] == schedule


@pytest.mark.parametrize("experiment", ["demo", "paper"])
def test_experiments_compose_and_instantiate(experiment):
    cfg = compose([f"experiment={experiment}"])
    model = instantiate(cfg.model)
    assert model.matcher.width == {"demo": 64, "paper": 128}[experiment]
    assert len(model.matcher.gnn.self_layers) <= 9
    if experiment == "paper":
        assert cfg.trainer.precision == "bf16-mixed" and cfg.datamodule.num_keypoints == 256
        assert model.matcher.config["self_k"] == [None] * 5 + [128, 128, 64, 64]
        optimizer = model.optimizer_factory(params=model.parameters())
        scheduler = model.scheduler_factory(optimizer=optimizer)
        rates = []
        for _ in range(17):
            rates.append(optimizer.param_groups[0]["lr"])
            optimizer.step()
            scheduler.step()
        assert rates[14] == pytest.approx(1e-3) and rates[15] == pytest.approx(1e-4)


def test_demo_composes_with_other_groups():
    cfg = compose(
        ["experiment=demo", "model/encoder=mdgat", "model/schedule=variant2", "model/loss=superglue"]
    )
    model = instantiate(cfg.model)
    assert type(model.matcher.encoder) is FPFHEncoder and type(model.loss) is SuperGlueLoss
    # 5 of variant2's 9 layers, k scaled from 256 to the demo's 128 keypoints
    assert model.matcher.config["cross_k"] == [None, None, None, 64, 32]


def test_test_matcher_config_demands_a_checkpoint():
    cfg = compose_config("test_matcher")
    assert OmegaConf.is_missing(cfg, "ckpt_path")
    assert cfg.task_name == "test_matcher" and cfg.model._target_ == "dfgat.lit.matcher_module.MatcherModule"


def test_schedules_adapt_to_fewer_layers_and_keypoints():
    dfgat = [None] * 5 + [128, 128, 64, 64]
    assert adapt_schedule(dfgat) == dfgat
    assert adapt_schedule(dfgat, num_layers=5) == [None, None, None, 128, 64]
    assert adapt_schedule(dfgat, num_keypoints=128) == [None] * 5 + [64, 64, 32, 32]
    assert adapt_schedule([256] * 9, num_layers=3, num_keypoints=128) == [128] * 3


# ---------------------------------------------------------------------------------------------
# The datamodule


def test_loader_workers_start_inside_a_joblib_sweep_job(fake_cache):
    """`hydra/launcher=joblib` runs each job in a loky worker, whose default start method would pickle
    the dataset for the loader's workers; before the fix every such job died on its first batch."""
    from joblib import Parallel, delayed

    protocol = OmegaConf.to_container(compose_config("train").protocol, resolve=True)
    (result,) = Parallel(n_jobs=2)(
        delayed(first_batch_in_this_process)(*fake_cache, protocol) for _ in range(1)
    )
    assert result == ("loky", K)


def datamodule(fake_cache, **settings) -> KeypointPairDataModule:
    cache_dir, pairs_dir = fake_cache
    protocol = OmegaConf.to_container(compose_config("train").protocol, resolve=True)
    options = dict(batch_size=2, num_keypoints=K, train_random_headings=True)
    module = KeypointPairDataModule(cache_dir, pairs_dir, protocol, **{**options, **settings})
    module.setup()
    return module


def _mapped_residual(batch) -> torch.Tensor:
    """max over real, shared keypoints of |T' q_i - s_i| (keypoint i is the same world point)."""
    q, s, transform = batch["src"], batch["ref"], batch["transform"].double()
    mapped = q["xyz"].double() @ transform[:, :3, :3].transpose(1, 2) + transform[:, None, :3, 3]
    both = (q["mask"] & s["mask"])[..., None]
    return ((mapped - s["xyz"].double()).norm(dim=-1, keepdim=True) * both).amax()


def test_random_headings_come_with_the_matching_ground_truth(fake_cache):
    module = datamodule(fake_cache)
    torch.manual_seed(0)
    seen = set()
    for _ in range(6):
        for batch in module.train_dataloader():
            assert _mapped_residual(batch) < 1e-4
            seen.update(zip(batch["src_heading"].tolist(), batch["ref_heading"].tolist()))
            # the recorded transform alone no longer maps turned entries onto each other
            turned = (batch["src_heading"] > 0) | (batch["ref_heading"] > 0)
            if turned.any():
                recorded = [module.datasets["train"].pairs[0].transform] * len(turned)
                wrong = dict(batch, transform=torch.from_numpy(np.stack(recorded)).float())
                assert _mapped_residual(wrong) > 1.0
    assert {q for q, _ in seen} == {0, 1, 2} and {s for _, s in seen} == {0, 1, 2}
    assert any(q != s for q, s in seen), "the two sides draw their headings independently"
    # the ground-truth assignment then finds every shared keypoint
    batch = next(iter(module.train_dataloader()))
    gt_rows, _ = ground_truth_assignment(
        batch["src"]["xyz"],
        batch["ref"]["xyz"],
        batch["transform"],
        0.5,
        batch["src"]["mask"],
        batch["ref"]["mask"],
    )
    shared = batch["src"]["mask"] & batch["ref"]["mask"]
    expected = torch.where(shared, torch.arange(K).expand_as(gt_rows), torch.full_like(gt_rows, K))
    assert torch.equal(gt_rows, expected)


def test_evaluation_uses_heading_zero_or_the_turned_source(fake_cache):
    batch = next(iter(datamodule(fake_cache).val_dataloader()))
    assert batch["src_heading"].tolist() == [0] and batch["ref_heading"].tolist() == [0]
    turned = next(iter(datamodule(fake_cache, eval_src_heading=1).test_dataloader()))
    assert turned["src_heading"].tolist() == [1] and turned["ref_heading"].tolist() == [0]
    assert _mapped_residual(turned) < 1e-4
    with pytest.raises(ValueError, match=r"eval_src_heading=2.*headings 0\.\.1"):
        datamodule(fake_cache, eval_src_heading=2)


def test_short_clouds_are_padded_and_masked(fake_cache, tmp_path):
    module = datamodule(fake_cache, train_random_headings=False)
    batch = module.collate([module.datasets["train"][i] for i in range(2)])  # pairs (1, 0) and (3, 2)
    assert batch["ref"]["mask"].sum(1).tolist() == [K, SHORT_FRAME[2]]  # ref frame 3 is short
    assert batch["ref"]["xyz"].shape == (2, K, 3) and batch["ref"]["patches"].shape == (2, K, P, 3)
    assert (batch["ref"]["xyz"][1, SHORT_FRAME[2] :] == 0).all()
    cfg = compose(tiny_overrides(fake_cache))
    model = instantiate(cfg.model).eval()
    with torch.no_grad():
        scores, log_assignment = model(batch["src"], batch["ref"])
        # whatever the padding holds, the real keypoints' assignment does not change
        noisy = {k: v.clone() for k, v in batch["ref"].items()}
        for name in ("xyz", "scores", "descriptors", "fpfh", "patches"):
            noisy[name][1, SHORT_FRAME[2] :] = 100 * torch.randn_like(noisy[name][1, SHORT_FRAME[2] :])
        _, noisy_assignment = model(batch["src"], noisy)
    real = SHORT_FRAME[2]
    torch.testing.assert_close(noisy_assignment[1, :, :real], log_assignment[1, :, :real])
    torch.testing.assert_close(noisy_assignment[1, :, -1], log_assignment[1, :, -1])
    assert (log_assignment[1, :, real:K] == MASKED_LOG_VALUE).all()
    assert torch.isfinite(scores).all()
    # a smaller K keeps each cloud's best-scored keypoints
    small = datamodule(fake_cache, num_keypoints=8, train_random_headings=False)
    item = small.datasets["train"][0]
    entry = KeypointCache.open(fake_cache[0]).read(0, 0, 0)
    assert sorted(item["src"]["scores"].tolist()) == pytest.approx(
        sorted(np.sort(entry.scores)[-8:].tolist())
    )


def test_a_cache_of_other_widths_is_named(fake_cache, tmp_path):
    cfg = compose(tiny_overrides(fake_cache) + ["model/encoder=global", "cache_features.global_dim=512"])
    with pytest.raises(ValueError, match=r"global_feature of width 512.*cache_features.global_dim=64"):
        tiny_trainer(tmp_path, fast_dev_run=1).fit(
            instantiate(cfg.model), datamodule=instantiate(cfg.datamodule)
        )


# ---------------------------------------------------------------------------------------------
# Training steps


def _one_step(fake_cache, tmp_path, overrides: list[str], **trainer_settings) -> MatcherModule:
    cfg = compose(tiny_overrides(fake_cache) + overrides)
    L.seed_everything(0, workers=True)
    model = instantiate(cfg.model)
    before = {k: v.detach().clone() for k, v in model.matcher.named_parameters()}
    trainer = tiny_trainer(tmp_path, fast_dev_run=1, **trainer_settings)  # one train and one val batch
    trainer.fit(model, datamodule=instantiate(cfg.datamodule))
    loss = trainer.callback_metrics["train/loss"]
    assert torch.isfinite(loss), f"{overrides}: loss {loss}"
    for key in ("val/precision", "val/accuracy", "val/recall", "val/f1", "val/f1_best", "val/f1@0.2"):
        assert key in trainer.callback_metrics, key
    changed = [k for k, v in model.matcher.named_parameters() if not torch.equal(v, before[k])]
    assert any(k.startswith("encoder.descriptor_mlp") or k.startswith("encoder.point_mlp") for k in changed)
    assert any(k.startswith("gnn.") for k in changed)
    return model


@pytest.mark.parametrize("encoder", list(ENCODERS))
def test_each_encoder_trains_one_step(fake_cache, tmp_path, encoder):
    _one_step(fake_cache, tmp_path, [f"model/encoder={encoder}"])


@pytest.mark.parametrize("schedule", SCHEDULES)
def test_each_schedule_trains_one_step(fake_cache, tmp_path, schedule):
    model = _one_step(fake_cache, tmp_path, [f"model/schedule={schedule}"])
    # 3 layers sampled from the 9 and k scaled from 256 to 32 keypoints: the top-k stays real
    expected = {
        "dfgat": [None, None, 8],
        "variant1": [16, 16, 8],
        "variant2": [None, None, 8],
        "full": [None, None, None],
    }[schedule]
    assert [layer.topk for layer in model.matcher.gnn.self_layers] == expected


@pytest.mark.parametrize("loss", list(LOSSES))
def test_each_loss_trains_one_step(fake_cache, tmp_path, loss):
    _one_step(fake_cache, tmp_path, [f"model/loss={loss}"])


def test_bf16_mixed_precision_trains(fake_cache, tmp_path):
    _one_step(fake_cache, tmp_path, [], precision="bf16-mixed")


def test_float16_autocast_step_has_finite_gradients(fake_cache):
    # Lightning runs "16-mixed" on CUDA only (on a CPU it falls back to bf16): autocast directly
    cfg = compose(tiny_overrides(fake_cache))
    model = instantiate(cfg.model)
    batch = next(iter(datamodule(fake_cache).train_dataloader()))
    with torch.autocast("cpu", dtype=torch.float16):
        out = model._step(batch)
    assert out["log_assignment"].dtype == torch.float32 and torch.isfinite(out["loss"])
    out["loss"].backward()
    grads = [p.grad for p in model.parameters() if p.grad is not None]
    assert grads and all(torch.isfinite(g).all() for g in grads)


def test_ground_truth_stays_float32_under_autocast(fake_cache):
    cfg = compose(tiny_overrides(fake_cache))
    model = instantiate(cfg.model)
    batch = next(iter(datamodule(fake_cache, train_random_headings=False).val_dataloader()))
    # keypoints about 50 m out, partners 0.3-0.49 m away: bfloat16 (a 0.25 m step at 50 m) moves some
    # of them across the 0.5 m radius
    generator = torch.Generator().manual_seed(0)
    src_xyz = 40 + 20 * torch.rand(1, K, 3, generator=generator)
    offset = torch.zeros(1, K, 3)
    offset[..., 0] = 0.3 + 0.19 * torch.rand(1, K, generator=generator)
    batch["src"]["xyz"], batch["ref"]["xyz"], batch["transform"] = (
        src_xyz,
        src_xyz + offset,
        torch.eye(4)[None],
    )
    reference, _ = ground_truth_assignment(src_xyz, src_xyz + offset, torch.eye(4)[None], 0.5)
    assert (reference < K).all()
    with torch.autocast("cpu", dtype=torch.bfloat16):
        unguarded, _ = ground_truth_assignment(src_xyz, src_xyz + offset, torch.eye(4)[None], 0.5)
        guarded = model._step(batch)["gt_rows"]
    assert not torch.equal(unguarded, reference), "the check needs a case bfloat16 gets wrong"
    assert torch.equal(guarded, reference)


# ---------------------------------------------------------------------------------------------
# Checkpoints and entry points


def test_checkpoint_loads_weights_only_rebuilds_and_resumes(fake_cache, tmp_path):
    from lightning.pytorch.callbacks import ModelCheckpoint

    cfg = compose(tiny_overrides(fake_cache))
    L.seed_everything(0, workers=True)
    first = instantiate(cfg.model)
    checkpoints = tmp_path / "checkpoints"

    def trainer(epochs):
        callback = ModelCheckpoint(dirpath=checkpoints, monitor="val/f1", mode="max", save_last=True)
        return tiny_trainer(tmp_path, max_epochs=epochs, callbacks=[callback], enable_checkpointing=True)

    trainer(1).fit(first, datamodule=instantiate(cfg.datamodule))
    last = checkpoints / "last.ckpt"
    state = torch.load(last, map_location="cpu", weights_only=True)
    assert state["global_step"] == 1 and state["epoch"] == 0
    assert state["hyper_parameters"]["match_radius"] == 0.5
    assert state["hyper_parameters"]["schedule"]["name"] == "dfgat"
    assert "f1_best.max_value" in state["state_dict"]
    # the recorded config rebuilds the network without the Hydra configs
    matcher = build_matcher(state["matcher_config"])
    weights = {
        k.removeprefix("matcher."): v for k, v in state["state_dict"].items() if k.startswith("matcher.")
    }
    matcher.load_state_dict(weights)

    resumed = instantiate(cfg.model)
    run = trainer(2)
    run.fit(resumed, datamodule=instantiate(cfg.datamodule), ckpt_path=str(last), weights_only=True)
    assert run.global_step == 2 and run.current_epoch == 2
    assert run.lr_scheduler_configs[0].scheduler.last_epoch == 2
    again = torch.load(last, map_location="cpu", weights_only=True)
    assert again["global_step"] == 2
    # val/f1_best continues over the resumed epochs
    assert again["state_dict"]["f1_best.max_value"] >= state["state_dict"]["f1_best.max_value"]


def test_train_then_eval_entry_points(fake_cache, tmp_path, capsys):
    from dfgat.workflow.matcher_metrics import test_matcher
    from dfgat.workflow.training import train

    run = tmp_path / "train"
    overrides = tiny_overrides(fake_cache) + [
        "datamodule.num_workers=1",  # the dataset travels to a worker process
        "trainer.max_epochs=1",
        "logger=csv",
        "callbacks=default",
        "~callbacks.progress_bar",
        "~callbacks.model_summary",
    ]
    metrics = train(compose(overrides, output_dir=run))
    assert {"train/loss", "val/f1", "val/f1_best", "test/f1", "test/precision"} <= set(metrics)
    checkpoint = next((run / "checkpoints").glob("epoch_*.ckpt"))

    # fine-tuning starts a fresh module from that checkpoint's matcher, and refuses another architecture
    from dfgat.checkpoints import CheckpointError
    from dfgat.workflow.training import start_from_weights

    fresh = instantiate(compose(overrides).model)
    trained = torch.load(checkpoint, map_location="cpu", weights_only=True)["state_dict"]
    assert start_from_weights(fresh, str(checkpoint)) == "matcher"
    for key, value in fresh.matcher.state_dict().items():
        torch.testing.assert_close(value, trained[f"matcher.{key}"])
    wider = instantiate(compose(overrides + ["model.matcher.width=48"]).model)
    with pytest.raises(
        CheckpointError, match=r"init_weights=.*its matcher is not the one .*width: stored 32, now 48"
    ):
        start_from_weights(wider, str(checkpoint))

    results = test_matcher(
        compose(overrides + [f"ckpt_path={checkpoint}"], config="test_matcher", output_dir=tmp_path / "eval")
    )
    assert results["test/f1"] == pytest.approx(metrics["test/f1"])
    table = capsys.readouterr().out
    assert "P (%)" in table and "F1 (%)" in table and "DFGAT paper" in table
    with pytest.raises(ValueError, match=r"encoder.name: checkpoint 'dfgat' vs config 'mdgat'"):
        test_matcher(
            compose(
                overrides + [f"ckpt_path={checkpoint}", "model/encoder=mdgat"],
                config="test_matcher",
                output_dir=tmp_path / "eval2",
            )
        )


@pytest.mark.parametrize("encoder", list(ENCODERS))
def test_concatenation_is_the_other_combine(fake_cache, encoder):
    cfg = compose(
        tiny_overrides(fake_cache) + [f"model/encoder={encoder}", "model.matcher.encoder.combine=concat"]
    )
    model = instantiate(cfg.model)
    assert model.matcher.encoder.config["combine"] == "concat"
    batch = next(iter(datamodule(fake_cache).val_dataloader()))
    assert model.matcher.encoder(batch["src"]).shape == (1, K, 32)
    with pytest.raises(ValueError, match="combine must be one of"):
        ENCODERS[encoder](width=32, combine="product")


def test_the_ground_truth_rule_and_the_positive_share_filter_reach_validation(fake_cache, tmp_path):
    """ground_truth=mdgat labels the loss and the metrics by MDGAT's rule; validation reports the
    matchable share and leaves out the pairs under min_positive_share."""
    cfg = compose(tiny_overrides(fake_cache) + ["ground_truth=mdgat"])
    model = instantiate(cfg.model)
    assert (model.hparams.gt_rule, model.hparams.min_positive_share) == ("mdgat", 0.1)
    data = instantiate(cfg.datamodule)
    batches = list(datamodule(fake_cache).val_dataloader())
    expected = torch.cat(
        [
            matchable_share(
                ground_truth_assignment(
                    b["src"]["xyz"],
                    b["ref"]["xyz"],
                    b["transform"],
                    0.5,
                    b["src"]["mask"],
                    b["ref"]["mask"],
                    "mdgat",
                )[0],
                K,
                b["src"]["mask"],
            )
            for b in batches
        ]
    )
    metrics = tiny_trainer(tmp_path).validate(model, datamodule=data, verbose=False)[0]
    assert metrics["val/matchable_share"] == pytest.approx(float(expected.mean()), abs=1e-6)
    assert metrics["val/pairs_left_out"] == 0
    model.hparams.min_positive_share = 1.01  # no pair has more than all of its keypoints matched
    metrics = tiny_trainer(tmp_path).validate(model, datamodule=data, verbose=False)[0]
    assert metrics["val/pairs_left_out"] == len(expected)
    with pytest.raises(InstantiationException, match=r"ground-truth rule .nearest."):
        instantiate(compose(tiny_overrides(fake_cache) + ["ground_truth.rule=nearest"]).model)


def _assignment_of(rows: torch.Tensor, columns: torch.Tensor, m: int, n: int, abstain: bool) -> torch.Tensor:
    """(M+1, N+1) log-assignment whose real part peaks at (rows, columns); with `abstain` every row's
    dustbin scores higher still, so no mutual match survives."""
    log_assignment = torch.full((m + 1, n + 1), -8.0)
    log_assignment[rows, columns] = -1.0
    if abstain:
        log_assignment[:, n] = -0.1
        log_assignment[m, :] = -0.1
    return log_assignment


@pytest.mark.parametrize("abstain", [False, True])
def test_validation_registers_every_pair_from_the_matchers_candidates(abstain):
    """val/success comes from poses fitted to the matcher's most confident rows: right when the
    peaks are the true partners (even under a dustbin that hides every mutual match: the candidates
    are still scored), wrong when they are random."""
    from lightning.pytorch.utilities.parsing import AttributeDict

    from dfgat.geometry.se3 import apply, make_transform, rotation_about_axes
    from dfgat.lit.matcher_module import _StageMetrics, candidate_rows

    rng = np.random.default_rng(0)
    m = n = 60
    src = rng.uniform(-20, 20, size=(m, 3))
    transform = make_transform(rotation_about_axes(0.01, -0.02, 2.5), np.array([4.0, -1.0, 0.2]))
    order = rng.permutation(n)
    ref = np.empty_like(src)
    ref[order] = apply(transform, src)
    truth = _assignment_of(torch.arange(m), torch.as_tensor(order), m, n, abstain)
    random = _assignment_of(torch.arange(m), torch.as_tensor(rng.permutation(n)), m, n, abstain)
    masks = torch.ones(2, m, dtype=torch.bool)
    out = {
        "log_assignment": torch.stack([truth, random]),
        "src_mask": masks,
        "ref_mask": masks,
        "src_xyz": torch.as_tensor(np.stack([src, src]), dtype=torch.float32),
        "ref_xyz": torch.as_tensor(np.stack([ref, ref]), dtype=torch.float32),
        "transform": torch.as_tensor(np.stack([transform, transform])),
    }
    candidates = candidate_rows(out["log_assignment"], masks, masks, count=32)
    assert [len(c) for c in candidates] == [32, 32]
    assert all(order[i] == j for i, j in candidates[0])
    module = MatcherModule.__new__(MatcherModule)
    torch.nn.Module.__init__(module)
    module._hparams = AttributeDict(pose_candidates=32, pose_ransac_distance=0.6, pose_ransac_iterations=500)
    metrics = _StageMetrics([])
    module._register(out, metrics)
    registration = metrics.registration.compute()
    assert int(registration["pairs"]) == 2 and float(registration["success"]) == 0.5
