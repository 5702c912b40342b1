# @package _global_
# VTOL (18-D), CPU default. Stages V and RA use the paper's discounted value (reach_margin_form
# false; why: docs/ablations.md, "Stabilising stage V"). experiment=vtol_fast halves stage V for
# slower machines.
# Measurements: docs/results/vtol.md.
algo:
  # measured with a fixed budget of updates, before the stop rule (algo.train.stop) was on, with
  # the slower actors of that time (no saturation bound), on replayed batches only (no fresh
  # states in V and RA) and with one-step targets and no floor under them, the best checkpoint
  # picked from every evaluation (no warm-up)
  train: {stop: {patience: null, min_updates: 0}}
  optim: {actor_lr: 3.0e-4, actor_update_interval: 2, saturation_bound: null}
  # the widths these results were measured with (the default's are half as wide)
  network: {actor_hidden: [128, 128], critic_hidden: [256, 256, 256]}
  reach_margin_form: false
  stages:
    H: {updates: 10000, tau: 0.01}
    V: {updates: 80000, gamma: 0.95, tau: 0.02, uniform_fraction: 0.0, target_steps: 1, value_floor: null}
    RA: {updates: 6000, gamma: 0.95, tau: 0.02, uniform_fraction: 0.0, target_steps: 1, value_floor: null}
# and with training scores from rollouts of 200 steps (the default: eval.steps)
eval: {train_steps: 200}
