# ras_torchrl: composed by Hydra. Groups: env/ (problem), algo/ (solver).
# Canonical calls:
#   python -m ras_torchrl env=double_integrator algo=tabular
defaults:
  - env: double_integrator
  - algo: tabular
  - _self_

seed: 0

hydra:
  run:
    dir: outputs/${env.name}/${algo.name}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}_${hydra.job.override_dirname}
  job:
    chdir: false
