# @package _global_
# Double integrator, CPU default (stage=all within 10 minutes on 2 cores; see README). Here every
# state outside the RAS set fails, so the paper's discounted V has no plateau at 0 and learns best.
# A critic in asinh space for stage V (stages.V.network.asinh_scale=0.01, 12k updates) got the RAS
# IoU to 0.974 on seed 0, but on seed 1 its best set (0.968) came with a pi_RAS that failed 57 % of
# its starts: off (README, "Critic in asinh space").
algo:
  reach_margin_form: false
  network:
    actor_hidden: [64, 64]
    critic_hidden: [128, 128, 128]
  stages:
    H: {updates: 6000, tau: 0.02}
    V: {updates: 6000, tau: 0.05}
    RA: {updates: 5000, tau: 0.05}
