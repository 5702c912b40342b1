# @package _global_
# The VTOL with a longer stage V (60k updates, 1.5 times the CPU default's): the stage-V score
# rose to a plateau of about 0.32 by 35k and held it to 60k; evaluated, accuracy 0.949 and pi_RAS
# success 0.971 (0.950 under the strongest adversary) against the default's 0.930 / 0.959 (README).
# About 70 min on the idle 2-core machine (estimated from the default's rates, not measured).
#   python -m ras_torchrl experiment=vtol_long
defaults:
  - override /env: vtol
algo:
  stages:
    V: {updates: 60000}
    RA: {updates: 20000}
