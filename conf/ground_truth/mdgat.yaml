# Ground truth as MDGAT's released code labels it (the paper's Table 1 is measured on MDGAT's test
# pairs): a keypoint's partner is the nearest keypoint of the other scan within 0.5 m, each side on its
# own (no mutual check), and test pairs with fewer than 10 % of their keypoints matched are left out.
# Use with protocol=mdgat for the figures the paper compares with.
#   dfgat-test-matcher ckpt_path=... protocol=mdgat ground_truth=mdgat
#   dfgat-eval protocol=mdgat ground_truth=mdgat
rule: mdgat
radius: 0.5
min_positive_share: 0.1
