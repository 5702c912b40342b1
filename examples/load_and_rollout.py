"""Load a trained run directory and roll its ``pi_RAS`` out against a chosen adversary, with a plot.

    python examples/load_and_rollout.py <run dir> [--adversary learned|bang_bang|center]
        [--starts 8] [--steps 200] [--out rollout.png]

The starts are drawn uniformly inside the learned RAS set ``{V > 0}`` (from the sampling box if
that is empty). The figure shows the
trajectories on the run's slice plane (``env.slice``) over the target and the unsafe set, and the
target margin ``g`` and safety margin ``l`` over time; the script prints the share of starts that
do the RAS task (reach the target, stay there, never unsafe).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import torch  # noqa: E402

import ras_torchrl  # noqa: E402
from ras_torchrl.data import sample_where  # noqa: E402
from ras_torchrl.figures import draw_regions  # noqa: E402
from ras_torchrl.trained import ADVERSARIES  # noqa: E402


def main(argv=None) -> float:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--adversary", default="learned", choices=ADVERSARIES)
    parser.add_argument("--starts", type=int, default=8)
    parser.add_argument("--steps", type=int, default=None, help="default: the run's eval.steps")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("rollout.png"))
    args = parser.parse_args(argv)

    run = ras_torchrl.load(args.run_dir)
    p = run.problem
    gen = torch.Generator().manual_seed(args.seed)
    x0 = sample_where(p, lambda x: run.V(x) > 0, args.starts, gen, what="the learned RAS set")
    where = "inside the learned RAS set"
    if not len(x0):  # an empty learned set (e.g. a smoke run): starts from the whole sampling box
        x0, where = p.sample(args.starts, gen), "from the sampling box (the learned RAS set is empty)"
    states, success = run.rollout(x0, args.adversary, args.steps, seed=args.seed)
    g, l = p.target_margin(states), p.safety_margin(states)  # [T + 1, B]

    plane = run.config.env.slice
    dims = tuple(plane.dims)
    fig, (ax, ax_g, ax_l) = plt.subplots(1, 3, figsize=(15, 4.5), constrained_layout=True)
    draw_regions(ax, p, list(plane.point), dims)
    for i in range(states.shape[1]):
        color = "C0" if success[i] else "C3"
        ax.plot(states[:, i, dims[0]], states[:, i, dims[1]], color=color, lw=1)
        ax.plot(states[0, i, dims[0]], states[0, i, dims[1]], "o", color=color, ms=4)
        ax_g.plot(g[:, i], color=color, lw=0.8)
        ax_l.plot(l[:, i], color=color, lw=0.8)
    rate = float(success.float().mean())
    ax.set_title(f"{p.name}: pi_RAS against {args.adversary} ({rate:.0%} succeed; red: fail)")
    for axis, label in ((ax_g, "target margin g"), (ax_l, "safety margin l")):
        axis.axhline(0, color="k", lw=0.8)
        axis.set_xlabel("step")
        axis.set_ylabel(label)
        axis.grid(alpha=0.3)
    fig.savefig(args.out, dpi=100)
    plt.close(fig)
    print(f"{int(success.sum())} of {len(success)} starts {where} do the RAS task against {args.adversary}")
    print(f"figure: {args.out}")
    return rate


if __name__ == "__main__":
    main()
