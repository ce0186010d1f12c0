# Full attention in every layer (a plain SuperGlue-style graph network). null = full attention.
name: full
self_k: [null, null, null, null, null, null, null, null, null]
cross_k: [null, null, null, null, null, null, null, null, null]
