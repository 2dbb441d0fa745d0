# `dhc experiments convergence --vehicle scheduled_estimate=config/experiments/scheduled_estimate.yaml`:
# the scheduled law at its defaults with the online normal estimate (n_source: estimate; the
# run's n_hat is its initial guess). docs/convergence.md, "Faster paths, measured".
/**:
  ros__parameters:
    convergence_law: scheduled
    n_source: estimate
