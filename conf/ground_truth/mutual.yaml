# Ground truth of keypoint matches, dfgat's default: keypoint i of the source and j of the reference
# match when each is the other's nearest keypoint under the pair's pose, closer than `radius` metres
# (a one-to-one assignment, what the Sinkhorn layer represents). Used alike by dfgat-train (loss and
# metrics), dfgat-test-matcher, dfgat-eval (Table 1) and the report's table headers.
#   dfgat-test-matcher ckpt_path=... ground_truth=mdgat   # the paper's protocol instead
rule: mutual
radius: 0.5               # metres (MDGAT)
min_positive_share: 0.0   # val/test pairs with a smaller share of keypoints that have a partner are left out
