# `dhc experiments convergence --vehicle p20_keep_direction=config/experiments/p20_keep_direction.yaml`:
# the P law at c1 = c2 = -20 saturated with keep_direction (the translation keeps the direction
# the law reads from H: noise free it takes the faster path of the turn, docs/convergence.md,
# "The minimum time"). docs/convergence.md, "Faster paths, measured".
/**:
  ros__parameters:
    c1: -20.0
    c2: -20.0
    keep_direction: true
