# @package _global_
# The VTOL with half the default's stage V (40k updates; the default of the previous release), for
# machines slower than this release's: stage=all took 45 min on an earlier 2-core machine with half
# this one's update rate, with Claim 2's accuracy 0.930 (the default's 80k: 0.950) and pi_RAS 0.959
# (0.929 under the strongest adversary) (README, VTOL results).
#   python -m ras_torchrl experiment=vtol_fast
defaults:
  - override /env: vtol
preset_env: vtol
algo:
  stages:
    V: {updates: 40000}
