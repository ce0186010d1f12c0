# The DFGAT matcher (encoder -> dynamic graph attention -> Sinkhorn) and its training: Adam 1e-3,
# then 1e-4 from epoch 15; gap loss; metrics at a confidence threshold.
#   model/encoder=dfgat|pointnet|global|mdgat  model/schedule=dfgat|variant1|variant2|full
#   model/loss=gap|superglue|triplet  model/lr_schedule=step|plateau
defaults:
  - encoder: dfgat    # its files place it at model.matcher.encoder
  - schedule: dfgat   # at model.schedule; the graph network reads it
  - loss: gap
  - lr_schedule: step  # at model.scheduler: step (1e-3, then 1e-4 from epoch 15) | plateau
  - _self_

_target_: dfgat.lit.matcher_module.MatcherModule
matcher:
  _target_: dfgat.models.matcher.DFGATMatcher
  width: 128
  gnn:
    _target_: dfgat.models.matcher.scheduled_attention_network
    width: ${model.matcher.width}
    heads: 4
    num_layers: null                            # null = the schedule's 9; fewer resample its decay
    num_keypoints: ${datamodule.num_keypoints}  # schedules are written for 256; k scales with K
    schedule: ${model.schedule}
  sinkhorn:
    _target_: dfgat.models.sinkhorn.Sinkhorn
    iterations: 20
    alpha_init: 1.0
optimizer:
  _target_: torch.optim.Adam
  _partial_: true
  lr: 1.0e-3
scheduler_monitor: val/f1   # what model/lr_schedule=plateau steps on
match_radius: ${ground_truth.radius}   # the ground-truth rule (conf/ground_truth): labels for loss and metrics
gt_rule: ${ground_truth.rule}
min_positive_share: ${ground_truth.min_positive_share}
match_threshold: 0.0        # confidence exp(Z_ij) a mutual match needs (SuperGlue: 0.2)
thresholds_for_best: [0.0, 0.1, 0.2, 0.3, 0.4, 0.5]
# how the top-k attention computes in this run: fused (one scaled_dot_product_attention, the fast one)
# or gathered (each query's k keys gathered: slower to train, the sum order the shipped matcher was trained
# in, so its recipe repeats it bit for bit); a way of computing, not a weight: bundles do not record it
attention_kernel: fused
