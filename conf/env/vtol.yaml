# VTOL taxi, 18-D (paper Sec. V-B-1). Constants: PROBLEMS.md section 3.
defaults:
  - env_schema  # the keys' types (ras_torchrl/config.py)
  - _self_
name: vtol
# any constant of envs.VTOL, e.g. {d_max: 0.2}
overrides: {}
# plane of the sets figure (sets.png): the ego's (x, y) at z = 0 and rest, the other VTOLs at
# rest at their way points
slice: {dims: [0, 1], point: [0, 0, 0, 0, 0, 0, 1.5, 1.5, 0, 0, 0, 0, -1.5, 1.0, 0, 0, 0, 0]}
