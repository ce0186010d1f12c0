"""What one evaluation is asked to do, as typed settings: dfgat-eval's config (conf/eval.yaml) turned
into `EvalSettings` once, by the workflow, so that nothing below it reads a Hydra config."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

# the settings a journal must agree on to be resumed, besides weights, data, methods and pairs
RESULT_SETTINGS = (
    "weights",
    "backbone_ckpt",
    "matcher_ckpt",
    "mdgat_ckpt",
    "num_keypoints",
    "split",
    "robustness",
    "candidates",
    "solver",
    "ransac_iterations",
    "ransac_confidence",
    "dense",
    "pose_matches",
    "fine_radius",
    "fine_distances",
    "seed",
)


@dataclass(frozen=True)
class EvalData:
    """Where the pairs come from: a KITTI-layout root with a protocol's pair lists (`type` kitti), or
    folders of scans with their own pairs files (`type` folder, `min_fitness`, `max_pairs_per_set`)."""

    name: str
    root: str
    type: str = "kitti"
    min_fitness: float = 0.0
    max_pairs_per_set: int | None = None


@dataclass(frozen=True)
class EvalSettings:
    """One evaluation: the data and its pairs (`protocol`: the protocol's mapping, `pairs_dir`,
    `split`), the weights and checkpoints, the methods, the pose settings every DFGAT row uses, and
    `benchmark` (the methods' own settings, `dfgat.eval.benchmark.BenchmarkSettings`' keys).
    `results`: the values of RESULT_SETTINGS as the config gave them, which key the journal."""

    data: EvalData
    protocol: Mapping[str, Any]
    pairs_dir: str
    split: str
    methods: tuple[str, ...]
    method_modules: tuple[str, ...]
    weights: str | None
    backbone_ckpt: str | None
    matcher_ckpt: str | None
    mdgat_ckpt: str | None
    num_keypoints: int | None
    robustness: bool
    seed: int
    device: str
    candidates: str
    solver: str
    ransac_iterations: int
    ransac_confidence: float
    dense: Mapping[str, Any]
    pose_matches: Any
    fine_radius: float
    fine_distances: Any
    other_settings: str
    benchmark: Mapping[str, Any]
    results: Mapping[str, Any]

    @property
    def protocol_name(self) -> str:
        return str(self.protocol["name"])


def eval_settings(config: Mapping[str, Any]) -> EvalSettings:
    """conf/eval.yaml's keys, resolved into plain containers -> EvalSettings."""
    data = config["data"]
    fine_distances = config["fine_distances"]
    return EvalSettings(
        data=EvalData(
            name=str(data["name"]),
            root=str(data["root"]),
            type=str(data.get("type", "kitti")),
            min_fitness=float(data.get("min_fitness", 0.0)),
            max_pairs_per_set=data.get("max_pairs_per_set"),
        ),
        protocol=dict(config["protocol"]),
        pairs_dir=str(config["paths"]["pairs_dir"]),
        split=str(config["split"]),
        methods=tuple(str(m) for m in config["methods"]),
        method_modules=tuple(str(m) for m in config.get("method_modules") or ()),
        weights=config.get("weights"),
        backbone_ckpt=config.get("backbone_ckpt"),
        matcher_ckpt=config.get("matcher_ckpt"),
        mdgat_ckpt=config.get("mdgat_ckpt"),
        num_keypoints=config.get("num_keypoints"),
        robustness=bool(config["robustness"]),
        seed=int(config["seed"]),
        device=str(config["device"]),
        candidates=str(config["candidates"]),
        solver=str(config["solver"]),
        ransac_iterations=int(config["ransac_iterations"]),
        ransac_confidence=float(config["ransac_confidence"]),
        dense=dict(config["dense"]),
        pose_matches=config["pose_matches"],
        fine_radius=float(config["fine_radius"]),
        fine_distances=tuple(fine_distances) if isinstance(fine_distances, list) else fine_distances,
        other_settings=str(config["other_settings"]),
        benchmark=dict(config["settings"]),
        results={key: config[key] for key in RESULT_SETTINGS},
    )
