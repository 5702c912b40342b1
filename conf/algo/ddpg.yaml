# Two-step max-min DDPG (paper Algorithm 1). CPU default: small networks, value critic.
defaults:
  - ddpg_schema  # the keys' types (ras_torchrl/config.py)
  - _self_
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
# the widths: the smallest measured that keeps the sets and the claims of the wider ones
# (docs/ablations.md, "Network width"); an update costs about half of one at [128, 128] / [256] x 3
network:
  actor_hidden: [64, 64]
  critic_hidden: [128, 128, 128]
  activation: silu
  # critic members; the stage's value is the lowest (2: twin critics, a set is claimed only where
  # both agree). Trained on the same target, the combined value also gives that target.
  ensemble: 1
  # c > 0: the critic learns w = asinh(W / c) and outputs W = c sinh(w) (same sign, so the same
  # sets); the regression in w resolves values of size c near the boundaries as finely as values
  # of size 1, where slow reaches (gamma^t g) are otherwise inside the critic's noise. 0: off
  asinh_scale: 0.0
  # critic="value": a box (control or disturbance) with at most this many corners adds them to the
  # actor's action as candidates. Targets take max_u min_d W'(f(x, u, d)) over the candidates, and
  # the stage's policy plays the candidate that wins max_u min_d W(f(x, u, d)) (a one-step
  # lookahead through the known f, like the grid solver's greedy policy; the corners hold the
  # optimum of a control-affine system). 0: the actors alone, as in the paper
  corners: 0
critic_loss:
  loss_function: l2          # l2 | l1 | smooth_l1 (TorchRL's distance_loss)
# torch.compile the loss computations of every update (the backward passes and optimiser steps stay
# eager); off by default (benchmarks/training_throughput.py --compile times both)
compile: false
# the actors' rate and how often they step: they must keep up with a critic whose targets move at
# tau 0.05, or the set stops where the actor's reaches end (docs/ablations.md, "The actors'
# learning rate")
optim:
  critic_lr: 1.0e-3
  actor_lr: 1.0e-3
  actor_update_interval: 1   # actor step every N critic steps
  max_grad_norm: 10.0        # null disables clipping
  # the actors' pre-tanh outputs are pulled back within this bound (a squared penalty beyond it,
  # in the unit box; tanh(4) = 0.9993 of the box's half-width): past it the tanh leaves no gradient,
  # and an actor stuck at a wrong corner stays there (docs/ablations.md, "Two problems nobody tuned
  # for"). null: no bound, as in the paper
  saturation_bound: 4.0
collector:
  num_envs: 256
  frames_per_batch: 1024     # env steps per collector batch
  updates_per_batch: 16      # gradient steps per collector batch
  init_random_frames: 16384  # random-action warm-up (uniform over both boxes)
  sigma: 0.1                 # exploration noise, fraction of each box's half-width
replay_buffer:
  size: 500000               # transitions held (uniform replay, TorchRL's TensorDictReplayBuffer)
# per stage: the cap on its gradient updates (train.stop ends it earlier once it has converged),
# the discount (null: algo.gamma), batch size, soft-update rate of the target networks, episode
# length, the fraction of resets drawn inside the target set T, the share of each batch drawn
# fresh and uniform over the sampling box instead of replayed (critic=value only: its targets go
# through the known f, so any state will do; docs/ablations.md, "Fresh uniform states", says where
# it helped and where it did not), with uniform_pool > 1 those fresh states being the ones nearest
# the learned boundary (smallest |W|) among uniform_pool times as many draws (V and RA: half of
# each batch, the nearest quarter of the draws; a Q critic replays its whole batch), the share of
# those fresh states drawn instead from the states that the failed rollouts of the training scores
# whose claims failed from more than 5 % visited (where the value claimed what its policy did not
# do, e.g. a rest point short of the target where the value is still positive; none before such a
# score; 0: none; docs/ablations.md, "Failed claims in the batches"), a disturbance
# box with at most disturbance_corners corners adding them to the disturbance actor's action in the
# targets' min over d, at each step of their path (the worst candidate) and in the min the control
# actor ascends (critic=value; 2-4 times an update's cost; the worst case of a
# control-affine system lies on them, so the value and the control learn against it, not against
# an actor that missed it; 0: the actor alone, as in the paper), the discounts it goes on at, in
# turn, once the stop rule (train.stop) has ended it, each from its best checkpoint and only while
# the previous one improved it (a discount that keeps slow reaches can be one at which the critic's
# errors grow; [] : none), the steps each target backs up along the target actors' path through f
# (critic=value; where the actors come to rest a value is gamma^k times itself, so a false positive
# there fades by 1 - gamma^k per backup, not 1 - gamma; 1: the paper's one-step target), with
# value_floor f > 0 the targets below -f times the stage's largest positive value (max gbar in H,
# max g in V and RA) raised to it (the sets depend only on the values' signs, which the floor
# keeps, and the critic fits a range of 1 + f times the positive one instead of the margins' whole
# depth; null: off), and this
# stage's network (null:
# algo.network's key; e.g. stages.V.network.asinh_scale=0.01 for stage V's critic only).
# The sets {H >= 0}, {V > 0} do not depend on the discount, but a reach after t steps is worth
# gamma^t g(x_t) in V and RA, which must stay above the critic's noise: 0.98 keeps a 100-step reach
# at 0.13 of its margin and a 200-step one at 0.018 (0.95: 0.006 and 3.5e-5). A larger tau moves
# values along the trajectories faster (one step of the backup per about 1/tau updates)
stages:
  H:
    updates: 12000
    gamma: null
    batch_size: 1024
    tau: 0.02
    # short episodes keep the states near the reset distribution (half in T), where the kernel
    # is decided; longer ones drift where the policies go (README, "Episode length of stage H").
    # V needs its policy's states: 50.
    episode_steps: 5
    target_fraction: 0.5
    uniform_fraction: 0.0
    uniform_pool: 1
    failure_share: 0.0
    disturbance_corners: 0
    retry_gammas: []
    target_steps: 1
    value_floor: null
    network: {actor_hidden: null, critic_hidden: null, activation: null, ensemble: null, asinh_scale: null, corners: null}
  V:
    updates: 20000
    gamma: 0.98
    batch_size: 1024
    tau: 0.05
    episode_steps: 50
    target_fraction: 0.1
    uniform_fraction: 0.5
    uniform_pool: 4
    failure_share: 0.25
    disturbance_corners: 0
    retry_gammas: []
    target_steps: 4
    value_floor: 1.0
    network: {actor_hidden: null, critic_hidden: null, activation: null, ensemble: null, asinh_scale: null, corners: null}
  RA:
    updates: 20000
    gamma: 0.98
    batch_size: 1024
    tau: 0.05
    episode_steps: 50
    target_fraction: 0.1
    uniform_fraction: 0.5
    uniform_pool: 4
    failure_share: 0.0
    disturbance_corners: 0
    retry_gammas: []
    target_steps: 4
    value_floor: 1.0
    network: {actor_hidden: null, critic_hidden: null, activation: null, ensemble: null, asinh_scale: null, corners: null}
train:
  log_interval: 100
  eval_interval: 1000
  checkpoint_interval: 500
  # a stage that stops when it is done: after `patience` evaluations whose score beat the score of
  # the last improvement by no more than `tolerance` (with a grid, nor the set's IoU with the
  # grid's the IoU of its last improvement: the precision in the score can fall while the set
  # grows), it ends before stages.<S>.updates (the cap). `min_updates` is a warm-up: no stop before
  # it, and the first evaluation at or after it replaces the warm-up's best checkpoint and score to
  # beat whatever its score (an early checkpoint's score against the learned disturbance says
  # little of how it holds against a stronger one)
  # null: every stage runs to its cap. Either way metrics.json says why each stage ended
  # (stop_<S>: patience | budget | time) and whether it had converged (converged_<S>: false for a
  # stage that reached its cap still improving in its last `patience` evaluations, or 3), with a
  # warning
  stop:
    patience: 3
    tolerance: 0.005
    min_updates: 6000
  # resume=true continues as the same run: the replay buffer (TorchRL's dumps) and the collector's
  # state (its state_dict and the envs' current states) are saved with every last checkpoint
  # (README, "Run directory": the cost); false: the buffer is refilled on resume
  exact_resume: false
