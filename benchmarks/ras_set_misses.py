"""Which starts does a learned RAS set get wrong? (the harvester discount study in the README)

    python benchmarks/ras_set_misses.py --problem harvester --h <run dir or H .pt> --v <run dir or V .pt>

Rolls ``pi_RAS`` out from uniform starts against the learned stage-V disturbance and prints the
share of starts that do the RAS task, the shares the set ``{V > 0}`` misses (false negatives)
or wrongly claims (false positives), the median ``V`` of the misses, and the median number of
steps until T and until the learned kernel (``H_g > 0``), for the misses and for the hits.
"""

from __future__ import annotations

import argparse

import torch

from envs import PROBLEMS, get_problem
from ras_torchrl.policy import SwitchingPolicy
from ras_torchrl.rollout import first_step, ras_task_success, rollout


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problem", choices=list(PROBLEMS), default="harvester")
    parser.add_argument("--h", required=True, help="stage-H run directory or checkpoint")
    parser.add_argument("--v", required=True, help="stage-V run directory or checkpoint")
    parser.add_argument("--starts", type=int, default=20_000)
    parser.add_argument("--steps", type=int, default=500)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    p = get_problem(args.problem)
    pi = SwitchingPolicy.from_run_dir(p, args.h, args.v)
    with torch.no_grad():
        x = p.sample(args.starts, generator=torch.Generator().manual_seed(args.seed))
        v = pi.v_nets.value()(x).squeeze(-1)
        states = rollout(p, x, pi, pi.v_nets.disturbance_policy, args.steps)
        ok, pred = ras_task_success(p, states), v > 0
        to_t = first_step(p.target_margin(states) > 0).float()
        to_as = first_step(pi.hg(states) > 0).float()
    miss, hit = ok & ~pred, ok & pred
    print(f"{args.starts} uniform starts, {args.steps} steps, learned adversary")
    print(f"RAS task done: {ok.float().mean():.3f}   claimed by V > 0: {pred.float().mean():.3f}")
    print(
        f"missed (done, V <= 0): {miss.float().mean():.4f}   "
        f"wrongly claimed: {(~ok & pred).float().mean():.4f}"
    )
    if miss.any():
        print(f"median V of the missed: {v[miss].median():.3f}")
        print(f"median steps to T: missed {to_t[miss].median():.0f}, claimed {to_t[hit].median():.0f}")
        print(
            f"median steps to the learned kernel: missed {to_as[miss].median():.0f}, "
            f"claimed {to_as[hit].median():.0f}"
        )
        print(f"missed that never reach the learned kernel: {(to_as[miss] > args.steps).float().mean():.3f}")


if __name__ == "__main__":
    main()
