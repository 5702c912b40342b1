"""Where a learned RAS set misses the grid's, and whether the policy or the value is to blame.

    python benchmarks/lookahead_gap.py RUN_DIR [--starts 40000] [--rollouts 1000] [--steps 500]

For a trained 2-D or 3-D run (its best stage-H and stage-V checkpoints) and the grid solution of
its problem (``eval.grid`` of the run's config): the share of uniform starts in the grid's RAS set,
in the learned set ``{V > 0}``, and in the grid's set but not the learned one (the misses); then,
from the misses, from the learned set and from the grid's set, the success of the RAS task
(``eval.steps`` steps, the learned stage-V disturbance) under

- ``pi_RAS`` as the run plays it;
- ``pi_RAS`` whose ``pi_V`` plays the winner of ``max_u min_d V(f(x, u, d))`` over the actor's
  action and the box corners (``network.corners=4``, the same networks);
- the grid's own switching policy (an upper reference).

A policy that fails where the grid's succeeds, and that the lookahead on the same ``V`` repairs, is a
policy (actor) gap, not a value gap. ``stage=eval`` reports the first two on the misses
(``eval.policy_gap``, ``ras_torchrl/verification/policy_gap.py``); this script adds the grid's
policy and the other groups of starts.
"""

from __future__ import annotations

import argparse

import torch
from omegaconf import OmegaConf

from envs import problem_from_config
from ras_torchrl.policy import SwitchingPolicy
from ras_torchrl.rollout import ras_task_success, rollout
from ras_torchrl.tabular import policies
from ras_torchrl.tabular.solver import solve_from_config


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir")
    parser.add_argument("--starts", type=int, default=40_000)
    parser.add_argument("--rollouts", type=int, default=1000, help="starts rolled out per group")
    parser.add_argument("--steps", type=int, default=None, help="default: the run's eval.steps")
    args = parser.parse_args()
    cfg = OmegaConf.load(f"{args.run_dir}/config.yaml")
    p = problem_from_config(cfg.env.name, cfg.env.get("problem"), cfg.env.get("overrides"))
    steps = args.steps or cfg.eval.steps
    pi = SwitchingPolicy.from_run_dir(p, args.run_dir, args.run_dir)
    look = SwitchingPolicy(p, pi.h_nets, pi.v_nets.with_corners(4), pi.hg_threshold)
    ref = solve_from_config(p, cfg.eval.grid, gamma=cfg.algo.gamma, device="cpu", progress=False)
    grid = policies.GridSwitchingPolicy(ref)
    x = p.sample(args.starts, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        learned = pi.v_nets.value()(x).squeeze(-1) > 0
        truth = policies.value_at(ref, "V", x) > 0
        miss = truth & ~learned
        share = lambda m: f"{m.float().mean():.3f}"  # noqa: E731
        iou = (truth & learned).sum() / (truth | learned).sum()
        print(f"{p.name}: grid RAS {share(truth)}, learned {share(learned)}, misses {share(miss)}", end="")
        print(f", IoU {iou:.3f}")
        print(f"{'starts':<14} {'pi_RAS':>8} {'lookahead pi_V':>15} {'grid policy':>12}")
        for name, mask in (("misses", miss), ("learned set", learned), ("grid RAS set", truth)):
            x0 = x[mask][: args.rollouts]
            rates = [
                ras_task_success(p, rollout(p, x0, control, pi.v_nets.disturbance_policy, steps))
                .float()
                .mean()
                for control in (pi, look, grid.control)
            ]
            print(f"{name:<14} {rates[0]:>8.3f} {rates[1]:>15.3f} {rates[2]:>12.3f}", flush=True)


if __name__ == "__main__":
    main()
