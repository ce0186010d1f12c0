# dfgat-eval: the registration benchmark. Every method on the same scan pairs of one split, with the
# paper's Table 1 (matching), Table 2 (failure rate, inlier ratio) and Table 3 (RTE, RRE, success).
#   dfgat-eval                                   # shipped weights, synthetic standard test split
#   dfgat-eval robustness=true                   # every source turned to a random heading
#   dfgat-eval data=kitti data.root=/data/kitti protocol=dfgat weights=path/to/bundle.pt
#   dfgat-eval matcher_ckpt=logs/train/runs/<run>/checkpoints/epoch_014.ckpt mdgat_ckpt=...
#   dfgat-eval hydra.run.dir=<a killed run's folder>   # resume: finished pairs are kept
# Outputs in the run folder: pairs.csv (per pair and method: errors, matches, timings),
# summary.json, thresholds.csv and report/ (Markdown, CSV and HTML tables; dfgat-report).
defaults:
  - _self_
  - paths: default
  - hydra: default
  - data: synthetic
  - protocol: standard
  - ground_truth: mutual  # mutual | mdgat: how keypoint matches are labelled

task_name: eval
tags: [eval]
seed: 0
torch_threads: null
device: cpu
weights: null       # a dfgat weights bundle (python -m dfgat.weights export) or multisensor; null = the shipped default
backbone_ckpt: null # a dfgat-train-backbone checkpoint in place of the bundle's backbone
matcher_ckpt: null  # a dfgat-train checkpoint in place of the bundle's matcher (trained on that backbone's cache)
mdgat_ckpt: null    # a dfgat-train checkpoint with model/encoder=mdgat: the MDGAT-style row (skipped without)
num_keypoints: null # keypoints per scan; null = the bundle's (256)
methods: [icp_identity, fpfh_ransac, fpfh_ransac_icp, kiss_matcher, keypoints_ransac, mdgat, dfgat, dfgat_icp]  # kiss_matcher: skipped unless kiss-matcher is installed; dense_ransac, dense_robin on request (DFGAT's default pose already uses the dense matches)
method_modules: []  # modules of your own methods (a registered BenchmarkMethod each), imported first
split: test
num_pairs: null     # the first N pairs of the split; null = all
robustness: false   # every source scan turned about its sensor: yaw over the full circle, roll/pitch 2 deg
# DFGAT's pose stage (dfgat.pipelines.register; the defaults are dfgat-register's, chosen in docs/benchmarks.md)
candidates: union   # where the pose's candidates come from: matcher | dense | union (matcher rows first)
solver: ransac      # which solver picks among them: ransac | robin_gnc (KISS-Matcher's ROBIN + GNC-TLS)
ransac_iterations: 50000  # RANSAC's hypotheses at most...
ransac_confidence: 0.999  # ...stopped early when more draws are pointless at this confidence
dense:
  samples: 2000     # points of each scan the dense matches are taken among (docs/benchmarks.md, "Speed")
  sampler: voxel    # voxel (an even grid) | fps (farthest points) | score (highest detection scores)
  ratio: 1.0        # Lowe's ratio test on top of the mutual check; 1.0 = off
pose_matches: 128   # the matcher's candidates: the most confident assignment rows (0 = the mutual matches only)
fine_radius: 2.0    # DFGAT's dense fine stage: patch radius (m) around matched keypoints; 0 = off
fine_distances: [0.3, 0.3]  # its refit rounds: residual (m) a dense match must stay under, per round
other_settings: refuse  # the run folder holds an evaluation with other settings: refuse | set_aside (moved to previous-<time>/)
settings:
  voxel_size: 0.3
  fpfh_iterations: 100000
  keypoint_ransac_distance: null  # null: 2 voxels of the backbone's first grid (0.6 m at 0.3 m)
  keypoint_ransac_iterations: 50000
  icp_distance: 0.6
  icp_iterations: 50
  match_radius: ${ground_truth.radius}  # conf/ground_truth
  gt_rule: ${ground_truth.rule}
  min_positive_share: ${ground_truth.min_positive_share}
  inlier_radius: 1.0
  thresholds: [0.0, 0.1, 0.2, 0.3, 0.4, 0.5]
