"""Benchmark of the tabular solver on the double integrator: solve time, iterations, accuracy.

    .venv/bin/python benchmarks/tabular_solve.py [--runs 3] [--resolutions 101 201 401] [--device cpu]
        [--threads N]

Prints, per resolution: the median solve time (H, V and RA) over ``--runs`` runs, the iterations per
stage, and the AS / RAS volumes against the polygon oracle; and, for comparison, the AS volume
of the plain semi-Lagrangian scheme (``H`` interpolated directly, no margin form, no cap).
"""

from __future__ import annotations

import argparse
import statistics

import torch

import envs
from ras_torchrl.config import load_group
from ras_torchrl.tabular import polygon
from ras_torchrl.tabular.actions import action_set
from ras_torchrl.tabular.bellman import TargetRule, make_game
from ras_torchrl.tabular.grid import make_grid
from ras_torchrl.tabular.solver import solve_from_config, value_iteration


def plain_kernel_volume(problem, cfg, resolution, device):
    """AS volume of the plain scheme ``H = min(gbar, gamma max min interp(H))``, ``AS = {H >= -1e-6}``."""
    grid = make_grid(problem, resolution, device=device)
    game = make_game(
        problem,
        grid,
        action_set(problem, "control", cfg.control_points, device=device),
        action_set(problem, "disturbance", cfg.disturbance_points, device=device),
    )
    nodes = grid.points()
    rule = TargetRule(
        "H plain",
        problem.gbar(nodes),
        lambda x: torch.full(x.shape[:-1], torch.inf),
        None,
        cfg.gamma,
        undiscounted=None,
        start_from_above=True,
    )
    H, _ = value_iteration(game, rule, cfg.tolerance, cfg.max_iterations)
    return grid.volume(H >= -1e-6)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--resolutions", type=int, nargs="+", default=[101, 201, 401])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's)")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    cfg = load_group("conf/algo/tabular.yaml")
    problem = envs.get_problem("double_integrator")
    kernel = polygon.viability_kernel(problem)
    ras = polygon.reach_avoid_stay_set(problem, kernel.polygon)
    print(f"torch threads: {torch.get_num_threads()}, device: {args.device}")
    print(
        f"oracle: AS {kernel.area:.4f} ({kernel.iterations} it), RAS {ras.area:.4f} ({ras.iterations} it); "
        f"continuous-time AS 16/3 = {16 / 3:.4f}"
    )
    for res in args.resolutions:
        times, sol = [], None
        for _ in range(args.runs):
            sol = solve_from_config(problem, cfg, resolution=res, device=args.device, progress=False)
            times.append(sol.solve_seconds)
        v = sol.volumes()
        iters = {k: c.iterations for k, c in sol.convergence.items()}
        plain = plain_kernel_volume(problem, cfg, res, args.device)
        runs = [round(t, 1) for t in times]
        print(
            f"res {res}: solve median {statistics.median(times):.2f} s (runs {runs}), "
            f"iterations {iters}\n"
            f"    AS {v['as_volume']:.4f} ({100 * (v['as_volume'] / kernel.area - 1):+.2f} %), "
            f"RAS {v['ras_volume']:.4f} ({100 * (v['ras_volume'] / ras.area - 1):+.2f} %), "
            f"RA {v['ra_volume']:.4f}; plain bilinear AS {plain:.4f} "
            f"({100 * (plain / kernel.area - 1):+.2f} %)"
        )


if __name__ == "__main__":
    main()
