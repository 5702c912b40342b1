# @package _global_
# The harvester with a longer stage V (40k updates, twice the CPU default's). The default run's
# stage V resumed from 20k to 40k (best at 34k): Claim 2's accuracy 0.975 (the default's 0.953),
# pi_RAS 0.994 (0.991 under `gradient`) (README, harvester results). stage=all not timed straight:
# about 50 min on the idle 2-core machine from the default's measured rates.
#   python -m ras_torchrl experiment=harvester_long
defaults:
  - override /env: harvester
algo:
  stages:
    V: {updates: 40000}
