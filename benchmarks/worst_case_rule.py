"""Whether the evaluation's ``worst_case`` adversary favours the RA policy.

    python benchmarks/worst_case_rule.py RUN_DIR [--starts 1000] [--steps 500] [--seed 0]

``worst_case`` (``ras_torchrl/verification/attack.py``) is greedy on ``pi_RAS``'s value (H in the
learned kernel, else V) against both policies of Claim 3. For a finished ``stage=all`` run this
prints the RAS task's success of ``pi_RAS`` and of the RA policy, from the same starts inside the
learned RAS set, under that rule and under the same adversary greedy on ``V_RA``: if the RA
policy did far worse against the adversary that follows its own value, the evaluation's rule
would be the one that made it look better than ``pi_RAS``.
"""

from __future__ import annotations

import argparse

import torch

import ras_torchrl
from ras_torchrl.checkpoint import load_stage
from ras_torchrl.rollout import ras_task_success, rollout
from ras_torchrl.verification.attack import sampled_worst_case, switching_value
from ras_torchrl.verification.claims import claim_starts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir")
    parser.add_argument("--starts", type=int, default=1000)
    parser.add_argument("--steps", type=int, default=500)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    run = ras_torchrl.load(args.run_dir)
    problem, pi_ras = run.problem, run.policy
    ra, _ = load_stage(problem, args.run_dir, "RA")
    v, v_ra = pi_ras.v_nets.value(), ra.value()
    learned = [pi_ras.v_nets.disturbance_policy, pi_ras.h_nets.disturbance_policy]
    rules = {
        "pi_RAS's value (the evaluation's)": switching_value(pi_ras, v),
        "V_RA": lambda x, nxt: v_ra(nxt).squeeze(-1),
    }
    with torch.no_grad():
        x0, _ = claim_starts(problem, v, args.starts, 0, torch.Generator().manual_seed(args.seed), "cpu")
        print(f"{len(x0)} starts inside the learned RAS set, {args.steps} steps")
        print("| worst_case greedy on | pi_RAS | RA policy |\n|---|---|---|")
        for name, value in rules.items():
            rates = []
            for control in (pi_ras, ra.control_policy):
                adversary = sampled_worst_case(
                    problem, control, value, learned, torch.Generator().manual_seed(args.seed + 1)
                )
                success = ras_task_success(problem, rollout(problem, x0, control, adversary, args.steps))
                rates.append(float(success.float().mean()))
            print(f"| {name} | {rates[0]:.3f} | {rates[1]:.3f} |")


if __name__ == "__main__":
    main()
