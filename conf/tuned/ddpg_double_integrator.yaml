# @package _global_
# Double integrator, CPU default (stage=all within 10 minutes on 2 cores; see README).
algo:
  network:
    actor_hidden: [64, 64]
    critic_hidden: [128, 128, 128]
  stages:
    H: {updates: 5000}
    V: {updates: 5000}
    RA: {updates: 5000}
