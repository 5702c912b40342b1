# @package _global_
# Double integrator, CPU default (stage=all in 13 minutes on 2 cores; see README). Here every
# state outside the RAS set fails, so the paper's discounted V has no plateau at 0 and learns best.
# Stage V's critic has two heads (algo.network.asinh_scale): the set's value learned as
# asinh(V / 0.01), and a plain value for the actors. From the same stage-H checkpoint, 12k updates:
# RAS IoU 0.976 / 0.985 on seeds 0 / 1 (the plain critic: 0.909 at 6k, 0.944 at best in 12k), and
# pi_RAS 0.990 / 0.979 under the strongest adversary (README, "Critic in asinh space").
algo:
  reach_margin_form: false
  network:
    actor_hidden: [64, 64]
    critic_hidden: [128, 128, 128]
  stages:
    H: {updates: 6000, tau: 0.02}
    V: {updates: 12000, tau: 0.05, network: {asinh_scale: 0.01}}
    RA: {updates: 5000, tau: 0.05}
