# @package _global_
# The VTOL with a longer stage V (80k updates, twice the CPU default's). The stage-V score rose
# from 0.308 at 40k to 0.347 at 60k and held 0.34-0.35 to 80k; evaluated, accuracy 0.930 at 40k
# (the default), 0.949 at 60k, 0.952 at 80k (README, VTOL results). Stage RA keeps the default's
# 6k updates (20k gave a weaker baseline: best at 11k).
#   python -m ras_torchrl experiment=vtol_long
defaults:
  - override /env: vtol
algo:
  stages:
    V: {updates: 80000}
