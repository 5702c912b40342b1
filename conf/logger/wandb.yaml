# Weights & Biases, on top of the CSV scalars (<run dir>/logs). Offline by default: runs are written
# to <run dir>/wandb and never need a network. To go online: `wandb login` once, then
# logger=wandb logger.mode=online; `wandb sync <run dir>/wandb/offline-run-*` uploads offline runs.
# The mode, first to last: logger.mode given on the command line, WANDB_MODE in the environment,
# then the value below (docs/usage.md, "Logging").
defaults:
  - wandb_schema  # the keys' types (ras_torchrl/config.py)
  - _self_
name: wandb
mode: offline  # offline | online | disabled
project: ras_torchrl
# null: the sweep directory's name in a multirun (every job of a sweep in one group), else the run's
group: null
tags: []       # added to the automatic ones: env, stage, algo
init: {}       # any other wandb.init argument, e.g. logger.init.entity=my-team
