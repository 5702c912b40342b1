# Two-step max-min DDPG (paper Algorithm 1). CPU default: small networks, value critic.
name: ddpg
# "value": state-value critic with targets through the known dynamics f (Algorithm 1 as printed);
# "q": Q(x, u, d) from stored transitions (the authors' code)
critic: value
gamma: 0.95
# stage H learns the margin form of H (positive inside the kernel, see ras_torchrl/targets.py):
# x is in AS iff H_margin(x) >= -hg_threshold; the same test gives H_g in stage V and the switch.
# A negative value keeps a margin from the learned kernel's boundary (a conservative AS).
hg_threshold: 0.0
# stages V and RA in margin form (values below 0 undiscounted: a state that never reaches gets its
# closest approach instead of 0-); false: the paper's discounted V (see ras_torchrl/targets.py)
reach_margin_form: true
# stages V and RA: factor on the positive part of the reach term (H_g in V, g in RA). {V > 0} does
# not depend on it (ras_torchrl/reachability.py, scale_reach); a reach after t steps is worth
# gamma^t * reach_scale * g, so a larger factor keeps slow reaches above the critic's noise
reach_scale: 1.0
# exponential moving average of the three networks' weights, W_avg <- decay * W_avg + (1 - decay) * W
# after every update (torch's AveragedModel): the averaged networks are the stage's result (its
# set, its policies, its checkpoints); the online ones only train. 0: off; 0.999 averages over
# about the last 1,000 updates. With it on, the logs also carry the online networks' eval/online_score
weight_average: 0.0
# critic="value" only: backups per target, along the target actors' path through the known
# dynamics f, bootstrapped from the target critic after the last (1: the paper's one-step target;
# k: a reach k steps ahead counts in one update; ras_torchrl/loss.py)
target_steps: 1
network:
  actor_hidden: [128, 128]
  critic_hidden: [256, 256, 256]
  activation: silu
  # critic members; the stage's value is the lowest (2: twin critics, a set is claimed only where
  # both agree). Trained on the same target, the combined value also gives that target.
  ensemble: 1
  # c > 0: the critic learns w = asinh(W / c) and outputs W = c sinh(w) (same sign, so the same
  # sets); the regression in w resolves values of size c near the boundaries as finely as values
  # of size 1, where slow reaches (gamma^t g) are otherwise inside the critic's noise. 0: off
  asinh_scale: 0.0
critic_loss:
  loss_function: l2          # l2 | l1 | smooth_l1 (TorchRL's distance_loss)
  td_weighted: false         # weight each state's loss by its |TD error| (LCRL)
# target-policy smoothing (TD3): clipped Gaussian noise on the target actors' actions, std and clip
# as fractions of each box's half-width (noise 0: off)
target_smoothing:
  noise: 0.0
  clip: 0.5
# discount schedule: a stage with stages.<S>.gamma_start anneals 1 - gamma geometrically from
# 1 - gamma_start to 1 - gamma over this fraction of its updates
gamma_anneal_fraction: 0.5
# torch.compile the loss computations of every update. Off: on a CPU the compiled updates were
# slower than eager ones (13.6-13.9 against 16.2-16.4 upd/s, benchmarks/training_throughput.py --compile)
compile: false
optim:
  critic_lr: 1.0e-3
  actor_lr: 3.0e-4
  actor_update_interval: 2   # actor step every N critic steps
  max_grad_norm: 10.0        # null disables clipping
  lr_end_factor: 1.0         # every lr decays linearly to lr * factor over the stage (1: constant)
collector:
  num_envs: 256
  frames_per_batch: 1024     # env steps per collector batch
  updates_per_batch: 16      # gradient steps per collector batch
  init_random_frames: 16384  # random-action warm-up (uniform over both boxes)
  sigma: 0.1                 # exploration noise, fraction of each box's half-width
replay_buffer:
  size: 500000
  # prioritized replay by the critic's |TD error| (TorchRL's TensorDictPrioritizedReplayBuffer)
  prioritized: false
  alpha: 0.6
  beta: 0.4
# per stage: gradient updates, batch size, soft-update rate of the target networks, episode length,
# the fraction of resets drawn inside the target set T, this stage's network (null: algo.network's
# key; e.g. stages.V.network.asinh_scale=0.01 for stage V's critic only), and the discount
# (null: algo.gamma; the
# sets {H >= 0}, {V > 0} do not depend on it, but a reach value gamma^t g(x_t) must stay above the
# critic's noise for slow reaches)
stages:
  H:
    updates: 6000
    gamma: null
    gamma_start: null
    batch_size: 1024
    tau: 0.005
    # short episodes keep the states near the reset distribution (half in T), where the kernel
    # is decided; at 100 steps they drift where the policies go, and the kernel comes out smaller
    # and less precise (README, "Episode length of stage H"). V needs its policy's states: 50.
    episode_steps: 5
    target_fraction: 0.5
    network: {actor_hidden: null, critic_hidden: null, activation: null, ensemble: null, asinh_scale: null}
  V:
    updates: 6000
    gamma: null
    gamma_start: null
    batch_size: 1024
    tau: 0.005
    episode_steps: 50
    target_fraction: 0.1
    network: {actor_hidden: null, critic_hidden: null, activation: null, ensemble: null, asinh_scale: null}
  RA:
    updates: 6000
    gamma: null
    gamma_start: null
    batch_size: 1024
    tau: 0.005
    episode_steps: 50
    target_fraction: 0.1
    network: {actor_hidden: null, critic_hidden: null, activation: null, ensemble: null, asinh_scale: null}
train:
  log_interval: 100
  eval_interval: 1000
  checkpoint_interval: 500
  # resume=true continues as the same run: the replay buffer (TorchRL's dumps) and the collector's
  # state (its state_dict and the envs' current states) are saved with every last checkpoint
  # (README, "Run directory": the cost); false: the buffer is refilled on resume
  exact_resume: false
  progress_bar: true
