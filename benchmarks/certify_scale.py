"""How much of a learned RAS set the grid certificate covers, and at what cost, by grid size.

    python benchmarks/certify_scale.py RUN_DIR [--env double_integrator]
                                       [--cells 65536 262144 1048576] [--splits 0 2]

``RUN_DIR``: a trained run (its best stage-H and stage-V checkpoints; ``env=custom`` problems:
``--problem module:Class``). For each grid size and number of splits, ``stage=certify``'s
algorithm (``ras_torchrl/verification/certify.py``) on ``pi_RAS``: the final grid, the cells
bounded, the certified share of the learned set (200,000 uniform states), the volumes of the
invariant set and of the certified set, the step bound, and the seconds. Torch's threads
(``--threads`` to set them).
"""

from __future__ import annotations

import argparse

import torch

import envs
from ras_torchrl.policy import SwitchingPolicy
from ras_torchrl.verification.certify import certify


def run_parser(description: str, env: str) -> argparse.ArgumentParser:
    """The arguments both certificate benchmarks take: a run, its problem, torch's threads."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("run_dir")
    parser.add_argument("--env", default=env)
    parser.add_argument("--problem", default=None, help="module:Class for env=custom")
    parser.add_argument("--threads", type=int, default=None)
    return parser


def learned_run(args) -> tuple:
    """``(problem, pi_RAS in float64, 200,000 uniform states of its learned RAS set)``."""
    if args.threads:
        torch.set_num_threads(args.threads)
    problem = envs.problem_from_config(args.env, args.problem, {})
    policy = SwitchingPolicy.from_run_dir(problem, args.run_dir).double()
    x = problem.sample(200_000, generator=torch.Generator().manual_seed(0)).double()
    with torch.no_grad():
        return problem, policy, x[policy.v_nets.value()(x).squeeze(-1) > 0]


def main() -> None:
    parser = run_parser(__doc__.splitlines()[0], "double_integrator")
    parser.add_argument("--cells", type=int, nargs="+", default=[4**7, 4**8, 4**9, 4**10])
    parser.add_argument("--splits", type=int, nargs="+", default=[0], help="certify.splits values")
    args = parser.parse_args()
    problem, policy, inside = learned_run(args)
    print(f"{problem.name}, torch {torch.__version__}, {torch.get_num_threads()} threads")
    print(f"{'cells':>9} {'splits':>6} {'per dim':>8} {'bounded':>9} {'certified share':>16} "
          f"{'stay volume':>12} {'certified volume':>17} {'step bound':>10} {'seconds':>8}")  # fmt: skip
    for cells in args.cells:
        for splits in args.splits:
            cert = certify(problem, policy, cells, splits=splits)
            share = float(cert.contains(inside).float().mean()) if len(inside) else 0.0
            vol = cert.grid.cell_volume
            print(
                f"{cells:>9} {splits:>6} {cert.grid.shape[0]:>8} {cert.bounded:>9} {share:>16.3f} "
                f"{int(cert.stay.sum()) * vol:>12.3f} {int(cert.certified.sum()) * vol:>17.3f} "
                f"{cert.steps:>10} {cert.seconds:>8.1f}",
                flush=True,
            )


if __name__ == "__main__":
    main()
