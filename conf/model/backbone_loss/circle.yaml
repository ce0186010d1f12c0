# Circle loss on backbone correspondences (D3Feat's margins) plus D3Feat's detection loss.
# safe_radius: correspondences whose ref points are farther apart than this are each other's
# negatives; 1.0 m is about 3 voxels of 0.3 m, the ratio D3Feat uses on 3DMatch.
_target_: dfgat.losses.descriptor.DescriptorDetectionLoss
detection_weight: 1.0
descriptor_loss:
  _target_: dfgat.losses.descriptor.CircleLoss
  positive_margin: 0.1
  negative_margin: 1.4
  positive_optimal: 0.1
  negative_optimal: 1.4
  log_scale: 10.0
  safe_radius: 1.0
