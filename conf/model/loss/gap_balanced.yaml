# The gap loss with its matched rows and its dustbin rows averaged separately and weighed equally
# (not the paper's loss: a test of why the gap loss as written learns to abstain).
_target_: dfgat.losses.matching.GapLoss
margin: 0.5
balanced: true
