# @package _global_
# The paper's VTOL hyperparameters (Table I): actor 512x4, critic 768x4, batch 512 (H and V),
# 100 epochs x 40,000 env steps, with the authors' other settings (Q critic, 16 envs, 2 gradient
# steps per 16 env steps, replay 40,000, episodes 500 / 100 steps, lr 1e-4 / 1e-3).
# About 500,000 updates per stage: meant for a GPU (device=cuda).
defaults:
  - override /env: vtol
preset_env: vtol
algo:
  critic: q
  network:
    actor_hidden: [512, 512, 512, 512]
    critic_hidden: [768, 768, 768, 768]
    activation: leaky_relu
  optim:
    critic_lr: 1.0e-3
    actor_lr: 1.0e-4
    actor_update_interval: 1
    max_grad_norm: null
  collector:
    num_envs: 16
    frames_per_batch: 16
    updates_per_batch: 2
    init_random_frames: 10000
    sigma: 0.1
  replay_buffer:
    size: 40000
  stages:
    H: {updates: 500000, batch_size: 512, tau: 0.005, episode_steps: 500, target_fraction: 0.0}
    V: {updates: 500000, gamma: 0.95, batch_size: 512, tau: 0.005, episode_steps: 100, target_fraction: 0.0}
    RA: {updates: 500000, gamma: 0.95, batch_size: 512, tau: 0.005, episode_steps: 100, target_fraction: 0.0}
  train:
    stop: {patience: null}  # the paper trains for a fixed number of steps
    eval_interval: 10000
    checkpoint_interval: 5000
