# @package _global_
# Smoke run of every stage in about a minute on a CPU, for any env: checks an install or a change
# end to end (checkpoints, metrics, figures). The sets it learns are not meant to be accurate.
#   python -m ras_torchrl experiment=quick env=vtol
algo:
  network:
    actor_hidden: [32, 32]
    critic_hidden: [64, 64]
  collector:
    num_envs: 64
    frames_per_batch: 512
    updates_per_batch: 8
    init_random_frames: 1024
  stages:
    H: {updates: 300, batch_size: 256}
    V: {updates: 300, batch_size: 256}
    RA: {updates: 300, batch_size: 256}
  train:
    stop: {patience: null}  # every stage runs its updates: a smoke test of the whole loop
    eval_interval: 100
    checkpoint_interval: 100
eval:
  n_inside: 200
  n_outside: 200
  steps: 200
  train_states: 200
  train_steps: 100
  best_response: {updates: 100}
  gradient: {iterations: 3}
  grid:
    resolution: 101
