# Gap loss (DFGAT default), REFERENCE section 2.
_target_: dfgat.losses.matching.GapLoss
margin: 0.5
