# @package _global_
# Harvester, CPU default: stage=all took 35 min on 2 cores (README, harvester results). Every stage
# uses the paper's gamma 0.95. Stage V at 0.97 (a previous default: reaches of 50+ steps keep a
# value gamma^t g above the critic's noise) collapsed after 2k updates in one run, and its pi_RAS
# failed 47 % of its starts under the gradient adversary; at 0.95 it kept improving, and 20k
# updates instead of 10k raised the accuracy from 0.911 to 0.953 and pi_RAS from 0.985 to 0.995.
algo:
  stages:
    H: {updates: 8000, tau: 0.01}
    V: {updates: 20000, tau: 0.02}
    RA: {updates: 10000, tau: 0.02}
