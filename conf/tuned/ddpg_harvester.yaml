# @package _global_
# Harvester, CPU default: stage=all took 23 min on this release's idle 2-core machine, with Claim 2's
# accuracy 0.978 and pi_RAS 0.996 (0.996 under the strongest adversary) (README, harvester results).
# Every stage uses the paper's gamma 0.95.
# Stage V at 0.97 (a previous default: reaches of 50+ steps keep a value gamma^t g above the
# critic's noise) collapsed after 2k updates in one run, and its pi_RAS failed 47 % of its starts
# under the gradient adversary; at 0.95 it kept improving: 10k, 20k and 40k updates gave accuracy
# 0.911, 0.953 and 0.976, and pi_RAS 0.985, 0.995 and 0.998 (batches of 1,024).
# Stage V's batches of 2,048 (the previous default: 1,024) lifted the accuracy on each of three
# seeds (0.976 / 0.964 / 0.960 -> 0.978 / 0.978 / 0.970) for 1.6 times stage V's time; pi_RAS
# moved within its noise (0.998 / 0.990 / 0.994 -> 0.996 / 0.991 / 0.991).
algo:
  stages:
    H: {updates: 8000, tau: 0.01}
    V: {updates: 40000, tau: 0.02, batch_size: 2048}
    RA: {updates: 10000, tau: 0.02}
