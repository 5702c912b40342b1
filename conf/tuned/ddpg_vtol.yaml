# @package _global_
# VTOL (18-D), CPU default: runs end to end on a CPU; see the README for what it reaches.
algo:
  stages:
    H: {updates: 10000, tau: 0.01}
    V: {updates: 5000, tau: 0.02}
    RA: {updates: 4000, tau: 0.02}
