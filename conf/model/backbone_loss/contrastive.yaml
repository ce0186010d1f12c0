# Hardest-negative contrastive loss on backbone correspondences (D3Feat's margins) plus D3Feat's
# detection loss. safe_radius as in circle.yaml.
_target_: dfgat.losses.descriptor.DescriptorDetectionLoss
detection_weight: 1.0
descriptor_loss:
  _target_: dfgat.losses.descriptor.ContrastiveLoss
  positive_margin: 0.1
  negative_margin: 1.4
  safe_radius: 1.0
