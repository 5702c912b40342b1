"""What a stage's training score costs at the horizons ``eval.train_steps`` can take.

    python benchmarks/training_score_cost.py [--repeats 3] [--problems double_integrator vtol ...]

For each problem, with the user default's networks (``conf/algo/ddpg.yaml``, fresh weights: a
rollout costs the same trained or not), seconds of one stage-V training score
(:class:`~ras_torchrl.verification.set_quality.SetEvaluator` without a grid: ``eval.train_states``
uniform starts, ``pi_RAS`` against the learned disturbance) at 200 steps (the old default) and at
``eval.steps`` = 500 (the default since 2026-12-25), medians of ``--repeats``. A stage scores
itself every ``algo.train.eval_interval`` (1,000) updates: compare with 1,000 updates' time at the
rates of ``benchmarks/training_throughput.py``.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import torch
from omegaconf import OmegaConf

from envs import get_problem
from ras_torchrl.config import load_group
from ras_torchrl.networks import StageNetworks
from ras_torchrl.verification.set_quality import SetEvaluator

CONF = Path(__file__).resolve().parents[1] / "conf"


def score_seconds(problem: str, steps: int, states: int, repeats: int) -> float:
    p = get_problem(problem)
    network = OmegaConf.to_container(load_group(CONF / "algo" / "ddpg.yaml").network)
    h_nets = StageNetworks(p, {"critic": "value", **network}).eval()
    v_nets = StageNetworks(p, {"critic": "value", **network}).eval()
    evaluator = SetEvaluator(p, "V", 0.0, None, h_nets, n_states=states, steps=steps)
    times = []
    with torch.no_grad():
        for _ in range(repeats):
            start = time.perf_counter()
            evaluator(v_nets)
            times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problems", nargs="+", default=["double_integrator", "harvester", "vtol"])
    parser.add_argument("--steps", nargs="+", type=int, default=[200, 500])
    parser.add_argument("--states", type=int, default=1000, help="eval.train_states")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    print(
        f"torch {torch.__version__}, {torch.get_num_threads()} threads; seconds per training score, "
        f"{args.states} starts, medians of {args.repeats}"
    )
    print("problem".ljust(20) + "".join(f"{s} steps".rjust(12) for s in args.steps) + "ratio".rjust(8))
    for problem in args.problems:
        secs = [score_seconds(problem, s, args.states, args.repeats) for s in args.steps]
        print(problem.ljust(20) + "".join(f"{t:12.2f}" for t in secs) + f"{secs[-1] / secs[0]:8.2f}")


if __name__ == "__main__":
    main()
