"""Environment steps per second: the PettingZoo env in a plain loop vs the batched TorchRL env.

    python benchmarks/env_throughput.py [--repeats 5] [--threads 1]

Prints the median of ``--repeats`` timings for each problem. The batched env is driven
through ``step_and_maybe_reset`` (what a TorchRL collector calls) with fixed random actions.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch

from envs import PROBLEMS
from envs.parallel import make_parallel_env
from envs.torchrl_env import make_torchrl_env


def pettingzoo_rate(name: str, steps: int) -> float:
    env = make_parallel_env(name, max_steps=200)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    acts = [
        {a: rng.uniform(env.action_space(a).low, env.action_space(a).high) for a in env.possible_agents}
        for _ in range(64)
    ]
    start = time.perf_counter()
    for k in range(steps):
        env.step(acts[k % 64])
        if not env.agents:
            env.reset()
    return steps / (time.perf_counter() - start)


def batched_rate(name: str, num_envs: int, steps: int) -> float:
    env = make_torchrl_env(name, num_envs=num_envs, max_steps=200, seed=0)
    td = env.reset()
    u = env.full_action_spec["control", "action"].rand()
    d = env.full_action_spec["disturbance", "action"].rand()
    for k in range(steps + 10):
        if k == 10:  # warm-up done
            start = time.perf_counter()
        td["control", "action"] = u
        td["disturbance", "action"] = d
        _, td = env.step_and_maybe_reset(td)
    return num_envs * steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    parser.add_argument("--num-envs", type=int, nargs="+", default=[1, 256, 4096])
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, {args.threads} thread(s), median of {args.repeats} runs, steps/s")
    print(f"{'problem':<18} {'pettingzoo':>12}" + "".join(f" {f'batched {n}':>15}" for n in args.num_envs))
    for name in PROBLEMS:
        pz = statistics.median(pettingzoo_rate(name, 2000) for _ in range(args.repeats))
        row = f"{name:<18} {pz:>12,.0f}"
        for n in args.num_envs:
            steps = max(50, min(2000, 200_000 // n))
            row += f" {statistics.median(batched_rate(name, n, steps) for _ in range(args.repeats)):>15,.0f}"
        print(row, flush=True)


if __name__ == "__main__":
    main()
