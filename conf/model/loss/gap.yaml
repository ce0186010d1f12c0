# Gap loss (DFGAT default).
_target_: dfgat.losses.matching.GapLoss
margin: 0.5
