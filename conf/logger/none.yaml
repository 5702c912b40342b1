defaults:
  - logger_schema  # the keys' types (ras_torchrl/config.py)
  - _self_
name: none
