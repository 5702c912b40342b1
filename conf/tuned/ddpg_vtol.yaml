# @package _global_
# VTOL (18-D), CPU default: stage=all within 60 min on 2 cores (README; V 20k and RA 6k updates fit it). Stages V and RA use the
# paper's discounted value: in margin form V collapsed after 4-8k updates (the claimed set grew
# while its precision fell), the discounted V kept improving to 12k and (an earlier probe) 30k (README, "Stabilising stage V").
algo:
  reach_margin_form: false
  stages:
    H: {updates: 10000, tau: 0.01}
    V: {updates: 20000, tau: 0.02}
    RA: {updates: 6000, tau: 0.02}
