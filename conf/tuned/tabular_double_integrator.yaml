# @package _global_
# algo=tabular: the start of the Fig. 3 switching-policy trajectory
algo:
  trajectory_start: [-3.0, 2.0]  # the Fig. 3 trajectory
