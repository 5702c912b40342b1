# @package _global_
# Harvester, CPU default (stage=all within 60 minutes on 2 cores; see README).
algo:
  stages:
    H: {updates: 20000, tau: 0.01}
    V: {updates: 20000, tau: 0.02}
    RA: {updates: 10000, tau: 0.02}
