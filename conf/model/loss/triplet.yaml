# Hardest-negative triplet loss, symmetric over rows and columns.
_target_: dfgat.losses.matching.TripletLoss
margin: 0.5
