defaults:
  - custom_schema  # the keys' types (ras_torchrl/config.py)
  - _self_
# Your own problem: a subclass of envs.Problem in your module (README, "Your own problem"), e.g.
#   python -m ras_torchrl env=custom env.problem=examples.dubins_wind:DubinsWind algo=tabular
#   python -m ras_torchrl env=custom env.problem=my_module:MyProblem +env.overrides.dt=0.05
# <module>:<Class>, imported from the current directory or PYTHONPATH; checked (envs.validate_problem)
# before any work
problem: null
# the run directories are outputs/custom/...; the problem keeps its own name in checkpoints and logs
name: custom
# any constant (dataclass field) of the class, e.g. {dt: 0.05}
overrides: {}
# plane of the figures: state dims on the axes, and the other coordinates (null: the centre of the
# sampling box)
slice: {dims: [0, 1], point: null}
