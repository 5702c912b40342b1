# @package _global_
# Double integrator, CPU default. Every state outside the RAS set fails, so the paper's discounted
# V and RA have no plateau at 0: reach_margin_form false keeps the paper's form.
# Stage V's critic has two heads (network.asinh_scale): the set's value learned as asinh(V / 0.01),
# and a plain value for the actors.
# Measurements: docs/results/double_integrator.md; the asinh critic: docs/ablations.md.
algo:
  # measured with a fixed budget of updates, before the stop rule (algo.train.stop) was on, with
  # the slower actors of that time (no saturation bound), on replayed batches only (no fresh
  # states in V and RA) and with one-step targets and no floor under them, the best checkpoint
  # picked from every evaluation (no warm-up)
  train: {stop: {patience: null, min_updates: 0}}
  optim: {actor_lr: 3.0e-4, actor_update_interval: 2, saturation_bound: null}
  reach_margin_form: false
  stages:
    H: {updates: 6000}
    V: {updates: 12000, gamma: 0.95, network: {asinh_scale: 0.01}, uniform_fraction: 0.0, target_steps: 1, value_floor: null}
    RA: {updates: 5000, gamma: 0.95, uniform_fraction: 0.0, target_steps: 1, value_floor: null}
# and with training scores from rollouts of 200 steps (the default: eval.steps)
eval: {train_steps: 200}
