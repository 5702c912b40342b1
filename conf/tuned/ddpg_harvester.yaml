# @package _global_
# Harvester, CPU default: stage=all on 2 cores in the time the README reports. Stage V uses
# gamma 0.97: reaches of 50+ steps keep a value gamma^t g above the critic's noise (0.95: the
# learned RAS set misses them; 0.99: the critic overestimates and pi_V fails). The RA baseline
# keeps 0.95: at 0.97 its policy stopped reaching T (best checkpoint at 1,000 updates).
algo:
  stages:
    H: {updates: 8000, tau: 0.01}
    V: {updates: 10000, tau: 0.02, gamma: 0.97}
    RA: {updates: 10000, tau: 0.02}
