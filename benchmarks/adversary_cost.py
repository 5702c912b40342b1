"""Seconds per adversary of ``stage=eval`` (Claims 2 and 3 under ``eval.adversaries``).

    python benchmarks/adversary_cost.py --problem harvester [--run-dir <trained run>] [--repeats 3]
        [--inside 1000 --outside 1000 --steps 500] [--threads 2] [overrides ...]

Each adversary's wall time against ``pi_RAS`` (all starts) and the RA policy (inside starts),
median of ``--repeats`` runs, at the problem's defaults (``conf/``: eval.*, tuned/ budgets and
network sizes; extra Hydra ``overrides`` such as ``eval.gradient.iterations=5`` apply). Without
``--run-dir`` the networks are untrained at the default sizes: the cost of a rollout does not
depend on the weights (their critics get random last layers, shifted so that ``V > 0`` on about
half of the box).
The ``gradient`` search optimises every start not yet falsified until ``eval.gradient.patience``
steps in a row find no new failure, or ``eval.gradient.iterations``; its cost depends on the
policy. ``gradient bound`` is its cost when nothing is ever falsified, at the cap (one step on all
starts and restarts, final replay included, times the cap); ``gradient at patience`` the same
search stopped by ``patience`` (a robust policy's cost).
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import time
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from envs import PROBLEMS, problem_from_config
from ras_torchrl.checkpoint import load_stage
from ras_torchrl.networks import StageNetworks
from ras_torchrl.policy import SwitchingPolicy
from ras_torchrl.verification.arena import ADVERSARIES
from ras_torchrl.verification.best_response import BestResponseSettings
from ras_torchrl.verification.claims import evaluate_claims
from ras_torchrl.verification.falsifier import GradientSettings, gradient_falsify

CONF = Path(__file__).resolve().parents[1] / "conf"


def networks(problem, cfg, run_dir):
    """``(H, V, RA)`` networks and the kernel threshold: a run's, or untrained at the default sizes."""
    if run_dir is not None:
        (h, _), (v, ckpt), (ra, _) = (load_stage(problem, run_dir, s) for s in ("H", "V", "RA"))
        return h, v, ra, ckpt["hg_threshold"]
    torch.manual_seed(0)
    nets = []
    for _ in range(3):
        n = (
            StageNetworks(problem, {"critic": cfg.algo.critic, **cfg.algo.network})
            .eval()
            .requires_grad_(False)
        )
        last = n.critic.module.net[-1]
        torch.nn.init.normal_(last.weight, std=0.5)
        last.bias -= n.value()(problem.sample(4096)).median()  # V > 0 on about half of the box
        nets.append(n)
    return (*nets, cfg.algo.hg_threshold)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problem", choices=list(PROBLEMS), default="harvester")
    parser.add_argument(
        "--run-dir", type=Path, default=None, help="trained run directory (else untrained nets)"
    )
    parser.add_argument("--inside", type=int, default=None, help="starts inside (default eval.n_inside)")
    parser.add_argument("--outside", type=int, default=None, help="starts outside (default eval.n_outside)")
    parser.add_argument("--steps", type=int, default=None, help="horizon (default eval.steps)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--adversaries", nargs="+", default=list(ADVERSARIES), choices=list(ADVERSARIES))
    parser.add_argument("overrides", nargs="*", help="Hydra overrides, e.g. experiment=quick")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose("config", overrides=[f"env={args.problem}", *args.overrides])
    e = cfg.eval
    n_in, n_out, steps = args.inside or e.n_inside, args.outside or e.n_outside, args.steps or e.steps
    p = problem_from_config(cfg.env.name, cfg.env.get("problem"), OmegaConf.to_container(cfg.env.overrides))
    h, v, ra, hg_threshold = networks(p, cfg, args.run_dir)
    gradient = GradientSettings(**e.gradient)
    best_response = BestResponseSettings(
        cfg.algo, hg_threshold=hg_threshold, seed=cfg.seed, **e.best_response
    )
    print(
        f"{p.name}: {n_in} + {n_out} starts, {steps} steps, torch {torch.__version__}, "
        f"{torch.get_num_threads()} threads, median of {args.repeats}; "
        f"best_response: {dict(e.best_response)}, gradient: {dataclasses.asdict(gradient)}"
    )

    def claims(names):
        with torch.no_grad():  # as stage=eval
            return evaluate_claims(
                p, h, v, ra, hg_threshold, n_in, n_out, steps, cfg.seed, names, e.worst_case_samples,
                gradient, best_response,
            )[0]  # fmt: skip

    def gradient_bound() -> float:
        """Seconds of one search step with every start searched (no learned restart to skip)."""
        pi = SwitchingPolicy(p, h, v, hg_threshold)
        x0 = p.sample(n_in + n_out, generator=torch.Generator().manual_seed(cfg.seed))
        one = dataclasses.replace(gradient, iterations=1)
        start = time.perf_counter()
        with torch.enable_grad():
            for control, x in ((pi, x0), (ra.control_policy, x0[:n_in])):
                gradient_falsify(p, control, x, steps, one, torch.Generator().manual_seed(0))
        return time.perf_counter() - start

    print(f"{'adversary':<16} {'seconds':>9}   (pi_RAS + RA; pi_RAS success inside the set against it)")
    total = 0.0
    for name in (
        "learned",
        *args.adversaries,
        *(("gradient bound",) if "gradient" in args.adversaries else ()),
    ):
        if name == "gradient bound":
            step = statistics.median(gradient_bound() for _ in range(args.repeats))
            print(f"{name:<16} {step * gradient.iterations:>9.1f}   (at the cap)")
            patience = step * (gradient.patience + 1)
            print(f"{'gradient at patience':<16} {patience:>9.1f}   (nothing falsified)")
            continue
        runs = [claims(() if name == "learned" else (name,)) for _ in range(args.repeats)]
        median = statistics.median(m[f"eval_seconds_{name}"] for m in runs)
        rate = runs[0]["ras_success_rate" + ("" if name == "learned" else f"_{name}")]
        total += median
        print(f"{name:<16} {median:>9.1f}   {'-' if rate is None else f'{rate:.3f}'}", flush=True)
    print(f"{'total':<16} {total:>9.1f}   (every adversary once; the bound not counted)")


if __name__ == "__main__":
    main()
