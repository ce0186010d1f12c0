# SuperGlue negative log-likelihood, each term normalised by its own count.
_target_: dfgat.losses.matching.SuperGlueLoss
