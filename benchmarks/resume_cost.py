"""Cost of ``algo.train.exact_resume``: time and disk of one replay-buffer save and load.

    python benchmarks/resume_cost.py [--problems vtol harvester] [--size 500000] [--repeats 3]

The buffer is filled to ``--size`` transitions of the problem's layout (what a stage's buffer
holds once full, ``algo.replay_buffer.size``), then saved and loaded as every ``last`` checkpoint
does it (:func:`ras_torchrl.checkpoint.save_buffer`, :func:`~ras_torchrl.checkpoint.load_buffer`).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import torch
from tensordict import TensorDict

from envs import PROBLEMS, get_problem
from ras_torchrl.checkpoint import load_buffer, save_buffer
from ras_torchrl.data import make_replay_buffer


def transitions(problem, n: int) -> TensorDict:
    x = problem.sample(n)
    u = torch.zeros(n, 1, problem.control_dim)
    d = torch.zeros(n, 1, problem.disturbance_dim)
    info = {"target_margin": torch.zeros(n, 1), "safety_margin": torch.zeros(n, 1)}
    control = TensorDict({"observation": x[:, None], "action": u, "info": info}, [n, 1])
    nxt = {"control": TensorDict({"observation": x[:, None]}, [n, 1])}
    return TensorDict(
        {"control": control, "disturbance": TensorDict({"action": d}, [n, 1]), "next": nxt}, [n]
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problems", nargs="+", default=list(PROBLEMS))
    parser.add_argument("--size", type=int, default=500_000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    print(f"{'problem':<18} {'MB on disk':>10} {'save s':>8} {'load s':>8}  (median of {args.repeats})")
    for name in args.problems:
        buffer = make_replay_buffer(args.size, 1024, "cpu")
        buffer.extend(transitions(get_problem(name), args.size))
        saves, loads = [], []
        for _ in range(args.repeats):
            with tempfile.TemporaryDirectory() as tmp:
                where = Path(tmp) / "H_buffer"
                start = time.perf_counter()
                save_buffer(buffer, where, updates=0)
                saves.append(time.perf_counter() - start)
                size = sum(f.stat().st_size for f in where.rglob("*") if f.is_file()) / 1e6
                start = time.perf_counter()
                assert load_buffer(make_replay_buffer(args.size, 1024, "cpu"), where, updates=0)
                loads.append(time.perf_counter() - start)
        print(f"{name:<18} {size:>10.1f} {statistics.median(saves):>8.2f} {statistics.median(loads):>8.2f}")


if __name__ == "__main__":
    main()
