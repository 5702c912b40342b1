# Grid (tabular) solver: value iteration for H, H_g, V and the RA baseline (ras_torchrl.tabular.run)
defaults:
  - tabular_schema  # the keys' types (ras_torchrl/config.py)
  - _self_
name: tabular
# 2-D problems (any 2-D or 3-D problem works; angle dims, envs.Problem.angle_dims, are periodic)
resolution: 401          # grid nodes per state axis (over the problem's sampling box)
control_points: 7        # values per control dimension, box corners included
disturbance_points: 5    # values per disturbance dimension, box corners included
# 3-D problems: these replace the three keys above (41^3 nodes, box-corner disturbances: the
# Dubins car in wind, examples/dubins_wind.py, solves in about 75 s on 1 CPU thread)
three_d:
  resolution: 41
  control_points: 7
  disturbance_points: 2
gamma: 0.95              # discount of H, V and V_RA
tolerance: 1.0e-4        # stop when max |W_k - W_{k-1}| <= tolerance (per stage)
# ... and no node's sign has changed for this many iterations: a reach after t steps is worth
# gamma^t g, below the tolerance after about 130 steps at gamma 0.95, while the set still grows
set_patience: 10
max_iterations: 2000     # per stage
device: cpu              # cpu or cuda
clbf: true               # compute the CLBF baseline (double integrator only)
# start of the Fig. 3 switching-policy trajectory (moved into RAS if outside); null: env.slice.point
trajectory_start: null
trajectory_steps: 200
