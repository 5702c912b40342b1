# @package _global_
# The VTOL with a longer stage V (60k updates, about twice the CPU default's time): the score kept
# rising to 30k on the default, so this preset is the budget the README's curve points to.
#   python -m ras_torchrl experiment=vtol_long
defaults:
  - override /env: vtol
algo:
  stages:
    V: {updates: 60000}
    RA: {updates: 20000}
