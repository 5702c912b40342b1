# CSV scalars under <run dir>/logs/
defaults:
  - logger_schema  # the keys' types (ras_torchrl/config.py)
  - _self_
name: csv
