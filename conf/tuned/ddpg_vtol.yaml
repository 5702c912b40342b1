# @package _global_
# VTOL (18-D), CPU default: stage=all took 45 min on the idle 2-core machine with these budgets
# (README, VTOL results; stage V's score plateaus from about 35k). Stages V and RA use the paper's
# discounted value: in margin form V collapsed after 4-8k updates (the claimed set grew while its
# precision fell); the discounted V kept improving to 60k (README, "Stabilising stage V").
algo:
  reach_margin_form: false
  stages:
    H: {updates: 10000, tau: 0.01}
    V: {updates: 40000, tau: 0.02}
    RA: {updates: 6000, tau: 0.02}
