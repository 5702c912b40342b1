# Grid (tabular) solver: value iteration for H, H_g, V and the RA baseline (ras_torchrl.tabular.run)
name: tabular
resolution: 401          # grid nodes per state axis (over the problem's sampling box)
control_points: 7        # values per control dimension, box corners included
disturbance_points: 5    # values per disturbance dimension, box corners included
gamma: 0.95              # discount of H, V and V_RA
tolerance: 1.0e-4        # stop when max |W_k - W_{k-1}| <= tolerance (per stage)
max_iterations: 2000     # per stage
device: cpu              # cpu or cuda
progress: true           # tqdm bar over the iterations
clbf: true               # compute the CLBF baseline (double integrator only)
trajectory_start: [-3.0, 2.0]   # start of the Fig. 3 switching-policy trajectory (moved into RAS if outside)
trajectory_steps: 200
