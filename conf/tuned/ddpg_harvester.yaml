# @package _global_
# Harvester, CPU default: stage=all took 16 min on this release's idle 2-core machine (about 50 min
# on an earlier release's slower one), with Claim 2's accuracy 0.976 and pi_RAS 0.998 (0.996 under
# the strongest adversary) (README, harvester results). Every stage uses the paper's gamma 0.95.
# Stage V at 0.97 (a previous default: reaches of 50+ steps keep a value gamma^t g above the
# critic's noise) collapsed after 2k updates in one run, and its pi_RAS failed 47 % of its starts
# under the gradient adversary; at 0.95 it kept improving: 10k, 20k and 40k updates gave accuracy
# 0.911, 0.953 and 0.976, and pi_RAS 0.985, 0.995 and 0.998.
algo:
  stages:
    H: {updates: 8000, tau: 0.01}
    V: {updates: 40000, tau: 0.02}
    RA: {updates: 10000, tau: 0.02}
