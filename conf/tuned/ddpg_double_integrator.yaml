# @package _global_
# Double integrator, CPU default (stage=all within 10 minutes on 2 cores; see README). Here every
# state outside the RAS set fails, so the paper's discounted V has no plateau at 0 and learns best.
# Stage V's critic learns asinh(V / 0.01) (algo.network.asinh_scale): from the same stage-H
# checkpoint, the RAS IoU against the grid rose from 0.909 to 0.959 at 6k updates and 0.974 at
# 12k, and at 12k pi_RAS succeeds from 0.995 of its set under the strongest adversary (0.814 at 6k:
# the policy needs the longer budget; README, "Critic in asinh space").
algo:
  reach_margin_form: false
  network:
    actor_hidden: [64, 64]
    critic_hidden: [128, 128, 128]
  stages:
    H: {updates: 6000, tau: 0.02}
    V: {updates: 12000, tau: 0.05, network: {asinh_scale: 0.01}}
    RA: {updates: 5000, tau: 0.05}
