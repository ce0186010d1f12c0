"""The learned matchers on the pair's described keypoints: a pipeline's match (encoder, graph
attention, Sinkhorn) and pose (`dfgat.pipelines.register`).

- mdgat: FPFH of the same keypoints through a matcher trained with the `mdgat` encoder (the
  MDGAT-style row; its pipeline has no fine stage).
- dfgat, dfgat_icp: the DFGAT matcher, then ICP from its pose.

Table 1 scores the mutual matches; the confidence-threshold table gets one row per threshold, once
per pipeline (dfgat_icp shares dfgat's matches)."""

from __future__ import annotations

from typing import ClassVar

from dfgat.eval.methods.base import BenchmarkMethod, PairContext, register_method
from dfgat.eval.records import PairRecord, match_record_values, threshold_records


class LearnedMatcherMethod(BenchmarkMethod):
    """A pipeline's pose on the described keypoints (the row named after `requires_pipeline`) and,
    when the family has one, its ICP-refined variant (`refined_name`)."""

    needs_keypoints = True
    requires_pipeline: ClassVar[str]
    refined_name: ClassVar[str | None] = None

    def run(self, pair: PairContext) -> list[PairRecord]:
        cfg, src, ref, name = pair.settings, pair.src_entry, pair.ref_entry, self.requires_pipeline
        assert src is not None and ref is not None  # needs_keypoints: the benchmark described them
        pipeline = pair.pipelines[name]
        matches = pipeline.match(src, ref)
        result = pipeline.pose(matches, src, ref)
        result.timings = {**pair.describe_timings, **matches.timings, **result.timings}
        values = match_record_values(
            matches.src_keypoints,
            matches.ref_keypoints,
            matches.mutual,
            pair.transform_gt,
            cfg.match_radius,
            cfg.inlier_radius,
            cfg.gt_rule,
        )
        pair.threshold_records += threshold_records(
            name, matches, pair.transform_gt, cfg.thresholds, cfg.match_radius, cfg.gt_rule
        )
        records = []
        if name in self.wanted:
            records.append(pair.record(name, result, **values, **pair.repeatability))
        if self.refined_name is not None and self.refined_name in self.wanted:
            records.append(
                pair.record(self.refined_name, pair.refine(result), **values, **pair.repeatability)
            )
        return records


@register_method
class MDGATStyle(LearnedMatcherMethod):
    labels = {"mdgat": "MDGAT-style (FPFH + GAT)"}
    requires_pipeline = "mdgat"


@register_method
class DFGAT(LearnedMatcherMethod):
    labels = {"dfgat": "DFGAT", "dfgat_icp": "DFGAT + ICP"}
    requires_pipeline = "dfgat"
    refined_name = "dfgat_icp"
