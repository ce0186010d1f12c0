# Variant 2: the DFGAT decay applied to both self- and cross-attention. null = full attention.
name: variant2
self_k: [null, null, null, null, null, 128, 128, 64, 64]
cross_k: [null, null, null, null, null, 128, 128, 64, 64]
