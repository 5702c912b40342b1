# Tractor unloading a moving harvester (paper Sec. V-B-2). Constants: PROBLEMS.md section 2.
defaults:
  - env_schema  # the keys' types (ras_torchrl/config.py)
  - _self_
name: harvester
# any constant of envs.Harvester, e.g. {harvester_speed: 1.2}
overrides: {}
# plane of the sets figure (sets.png): (x1, x2) with the tractor heading along the harvester
# (theta = 0) at the harvester's base speed (v = 1, x5 = 0)
slice: {dims: [0, 1], point: [0.0, -2.0, 0.0, 1.0, 0.0]}
