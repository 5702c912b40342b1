# @package _global_
# Harvester, CPU default: about 35 minutes of training on 2 cores (see README).
algo:
  stages:
    H: {updates: 14000, tau: 0.01}
    V: {updates: 8000, tau: 0.02}
    RA: {updates: 5000, tau: 0.02}
