# DFGAT paper default: self-attention full for 5 layers then decays to 128, 128, 64, 64; cross full.
# null = full attention (every real key).
name: dfgat
self_k: [null, null, null, null, null, 128, 128, 64, 64]
cross_k: [null, null, null, null, null, null, null, null, null]
