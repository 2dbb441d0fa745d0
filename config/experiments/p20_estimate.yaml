# `dhc experiments convergence --vehicle p20_estimate=config/experiments/p20_estimate.yaml`:
# the P law at c1 = c2 = -20 (the sweep's best gain) with the online normal estimate
# (n_source: estimate; the run's n_hat is its initial guess). docs/convergence.md,
# "Faster paths, measured".
/**:
  ros__parameters:
    c1: -20.0
    c2: -20.0
    n_source: estimate
