# @package _global_
# Harvester, CPU default: every stage at the paper's gamma 0.95 (algo.gamma), V and RA in margin
# form (algo.reach_margin_form, true by default); stage V trains longest, on batches of 2,048.
# Measurements: docs/results/harvester.md; the discount and batch-size studies: docs/ablations.md.
algo:
  # measured with a fixed budget of updates, before the stop rule (algo.train.stop) was on, with
  # the slower actors of that time (no saturation bound), on replayed batches only (no fresh
  # states in V and RA) and with one-step targets and no floor under them, the best checkpoint
  # picked from every evaluation (no warm-up)
  train: {stop: {patience: null, min_updates: 0}}
  optim: {actor_lr: 3.0e-4, actor_update_interval: 2, saturation_bound: null}
  # the widths these results were measured with (the default's are half as wide)
  network: {actor_hidden: [128, 128], critic_hidden: [256, 256, 256]}
  stages:
    H: {updates: 8000, tau: 0.01}
    V: {updates: 40000, gamma: 0.95, tau: 0.02, batch_size: 2048, uniform_fraction: 0.0, target_steps: 1, value_floor: null}
    RA: {updates: 10000, gamma: 0.95, tau: 0.02, uniform_fraction: 0.0, target_steps: 1, value_floor: null}
# and with training scores from rollouts of 200 steps (the default: eval.steps)
eval: {train_steps: 200}
