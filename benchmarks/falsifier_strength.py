"""How many starts does the gradient falsifier falsify, and at what cost, against fixed budgets?

On a trained run directory (stages H, V and RA), from the same starts inside the learned RAS set,
for the RA policy and ``pi_RAS``: the default search (``eval.gradient``: it runs until it stops
finding failures), the previous fixed default (10 Adam steps over the first 100 steps), and a
fixed-budget reference (60 Adam steps over the whole horizon, 3 restarts, every start every step,
no early stop). Prints the starts falsified, the search steps and the seconds of each.

    python benchmarks/falsifier_strength.py <run dir> [--starts 500] [--steps 500] [--threads 2]
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import torch

import ras_torchrl
from ras_torchrl.checkpoint import load_stage
from ras_torchrl.data import sample_where
from ras_torchrl.verification.attack import play
from ras_torchrl.verification.falsifier import GradientSettings, gradient_falsify


def attacks() -> dict[str, GradientSettings]:
    default = GradientSettings()  # eval.gradient's defaults
    return {
        "default (converging)": default,
        "previous default (10 steps, first 100)": dataclasses.replace(
            default, iterations=10, horizon=100, patience=10
        ),
        "reference (60 steps, whole horizon)": dataclasses.replace(
            default, iterations=60, horizon=None, patience=60
        ),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--starts", type=int, default=500)
    parser.add_argument("--steps", type=int, default=None, help="default: the run's eval.steps")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    run = ras_torchrl.load(args.run_dir)
    p, cfg = run.problem, run.config
    steps = int(args.steps or cfg.eval.steps)
    ra, _ = load_stage(p, args.run_dir, "RA")
    gen = torch.Generator().manual_seed(args.seed)
    with torch.no_grad():
        x0 = sample_where(p, lambda x: run.V(x) > 0, args.starts, gen, what="the learned RAS set")
    print(f"{p.name}: {len(x0)} starts inside the learned RAS set, {steps} steps, {args.threads} threads")
    policies = {"RA policy": ra.control_policy, "pi_RAS": run.policy}
    print(f"{'policy':10} {'attack':42} {'falsified':>9} {'steps':>6} {'seconds':>8}")
    for label, control in policies.items():
        with torch.no_grad():
            learned = play(p, x0, control, run.policy.v_nets.disturbance_policy, steps)
        print(f"{label:10} {'learned disturbance':42} {int((~learned.success).sum()):9d} {'':>6} {'':>8}")
        for name, settings in attacks().items():
            start = time.perf_counter()
            with torch.enable_grad():
                found = gradient_falsify(
                    p, control, x0, steps, settings, torch.Generator().manual_seed(args.seed), learned
                )
            seconds = time.perf_counter() - start
            falsified = int((~found.success).sum())
            print(f"{label:10} {name:42} {falsified:9d} {len(found.history):6d} {seconds:8.1f}")


if __name__ == "__main__":
    main()
