# @package _global_
# Harvester, CPU default: stage=all on 2 cores in the time the README reports. Every stage uses the
# paper's gamma 0.95. Stage V at 0.97 (the previous default: reaches of 50+ steps keep a value
# gamma^t g above the critic's noise) collapsed after 2k updates in this release's run and its
# pi_RAS failed 47 % of its starts under the gradient adversary; at 0.95 on the same H it kept
# improving, and pi_RAS held 0.979 against every adversary (README, harvester results).
algo:
  stages:
    H: {updates: 8000, tau: 0.01}
    V: {updates: 10000, tau: 0.02}
    RA: {updates: 10000, tau: 0.02}
