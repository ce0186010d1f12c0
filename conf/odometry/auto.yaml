# How dfgat-pairs poses your own drive (data=own) when you give no poses file: KISS-ICP odometry,
# registration odometry (each scan registered by dfgat to the scans before it, then ICP, with a pose
# graph where they disagree), or auto: KISS-ICP, checked step by step by ICP, and registration
# odometry when KISS-ICP's motion is implausible (keyframe drives, scans metres apart).
#   dfgat-pairs data=own data.scans=DIR                          # odometry=auto
#   dfgat-pairs data=own data.scans=DIR odometry=registration    # keyframes: skip the check
#   dfgat-pairs data=own data.scans=DIR odometry=kiss_icp odometry.kiss_icp.max_range=30
method: auto                # auto | kiss_icp | registration
kiss_icp:                   # KISS-ICP: voxel = max_range / 100 unless voxel_size is set
  max_range: 100.0
  min_range: 0.5
  voxel_size: null
check:                      # auto: each KISS-ICP step refined by point-to-plane ICP; a step fails when
  max_correspondence_distance: 0.3   # ICP keeps under min_fitness of the scan within the distance, or
  voxel_size: 0.1                    # moves the step more than max_correction_m / _deg; more than
  min_fitness: 0.3                   # max_failed_share of the steps failing is implausible motion
  max_correction_m: 0.5
  max_correction_deg: 2.0
  max_failed_share: 0.1
registration:
  weights: null             # a weights bundle; null = the shipped weights
  device: cpu
  skip: 2                   # edges to the 2 scans before each; 1 = consecutive only (no check, no graph)
  icp_distances: [1.0, 0.3] # ICP rounds after dfgat's pose, coarse to fine (m)
  min_fitness: 0.3          # an edge whose last ICP round fits less is not trusted
  max_disagreement_m: 0.2   # a skip edge this far from the chained poses calls the pose graph
  max_disagreement_deg: 1.0
  edge_prune_threshold: 0.25
  max_icp_move_m: 0.15      # an edge's ICP moving dfgat's pose further than this is not taken: a sparse
  max_icp_move_deg: 2.0     #   sensor's rings snap onto the rings before (dfgat's pose kept, fit measured there)
  motion_prior_m: 2.0       # a scan no edge is trusted for: its nearest edge is taken only within 2 m + 3/4
  motion_prior_share: 0.75  #   of the step before, and 90 deg, of that step repeated; else that step (a failed
  motion_prior_deg: 90.0    #   registration slid back a step or turned end for end costs a speed change instead;
                            #   a right edge after a turn, where the repeated step is off, stays within it)
  deterministic: false      # dfgat's own ICP and fixed-order sums: a drive repeats bit for bit (--deterministic)
  loops:                    # loop closures (dfgat.pipelines.loops; --no-loops switches them off)
    enabled: true
    radius_m: 10.0          # a revisit candidate: an earlier scan this close by the chained poses,
    min_travel_m: 40.0      #   left at least this far back along the drive,
    spacing: 5              #   for every 5th scan at most,
    spacing_m: 0.0          #   and this far along from the last candidate (m; 18 with spacing 1: a
                            #   candidate every 18 m whatever the keyframes' spacing; no better on
                            #   keyframes 13-29 m apart, docs/benchmarks.md)
    max_drift_share: 0.05   # a verified loop edge within 2 m + 5 % of the travel between its scans
    max_drift_m: 2.0        #   of the chain (and 5 deg per 100 m): else two places, not one
    max_drift_deg_per_100m: 5.0
    max_residual_m: 0.5     # a kept loop edge this far from the settled poses: the worst such one is
    max_residual_deg: 2.0   #   dropped and the graph settled again
    max_rounds: 10          # the candidates searched again in the poses the verified loops settled
