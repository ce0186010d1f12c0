# Variant 1: self-attention k = 128 for 7 layers then 64, 64; cross k = 256 (= full for 256 keypoints).
name: variant1
self_k: [128, 128, 128, 128, 128, 128, 128, 64, 64]
cross_k: [256, 256, 256, 256, 256, 256, 256, 256, 256]
