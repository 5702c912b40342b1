# @package _global_
# The VTOL with half the default's stage V (40k updates, an earlier default), for machines slower
# than the one the default was timed on: shorter, and less accurate.
# Measurements: docs/results/vtol.md.
#   python -m ras_torchrl experiment=vtol_fast
defaults:
  - override /env: vtol
preset_env: vtol
algo:
  stages:
    V: {updates: 40000}
