# @package _global_
# The VTOL with a longer stage V (60k updates, 1.5 times the CPU default's): the stage-V score
# rose from 0.308 at 40k to 0.347 at 60k; evaluated, accuracy 0.949 and pi_RAS success 0.966
# (0.946 under the strongest adversary) against the default's 0.930 / 0.959 (README).
# stage=all took 70 min on the idle 2-core machine (threads=2).
#   python -m ras_torchrl experiment=vtol_long
defaults:
  - override /env: vtol
algo:
  stages:
    V: {updates: 60000}
    RA: {updates: 20000}
