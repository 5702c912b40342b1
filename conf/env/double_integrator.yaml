# Double integrator (paper Sec. V-A). Constants: shared/spec/PROBLEMS.md section 1.
defaults:
  - env_schema  # the keys' types (ras_torchrl/config.py)
  - _self_
name: double_integrator
# any constant of envs.DoubleIntegrator, e.g. {d_max: 1.0, dt: 0.05}
overrides: {}
# plane of the sets figure (sets.png): state dims on the axes, and the other coordinates
slice: {dims: [0, 1], point: [0.0, 0.0]}
