# @package _global_
# VTOL (18-D), CPU default: stage=all took 42 min on the idle 2-core machine of this release with
# these budgets (README, VTOL results), with Claim 2's accuracy 0.950 and pi_RAS 0.963 (0.944 under
# the strongest adversary). Stage V's score rose to 0.308 at 40k and 0.340 at 60k, and held
# 0.34-0.36 to 80k. On a machine with half this update rate (an earlier release's), the same run
# takes about 75 min: `experiment=vtol_fast` (V 40k, 45 min there, accuracy 0.930) fits the hour.
# Stages V and RA use the paper's discounted value: in margin form V collapsed after 4-8k updates
# (the claimed set grew while its precision fell); the discounted V kept improving to 80k
# (README, "Stabilising stage V").
algo:
  reach_margin_form: false
  stages:
    H: {updates: 10000, tau: 0.01}
    V: {updates: 80000, tau: 0.02}
    RA: {updates: 6000, tau: 0.02}
