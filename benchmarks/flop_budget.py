"""FLOPs per update of each stage, and how close the training loop comes to a plain matmul's rate.

    python benchmarks/flop_budget.py [--problems double_integrator harvester vtol] [--updates 300]
                                     [--repeats 3] [--stages H V RA]

For each problem (its CPU-default sizes: ``conf/algo/ddpg.yaml`` + ``conf/tuned/ddpg_<problem>.yaml``;
a user problem given as ``module:Class``, e.g. ``examples.dubins_wind:DubinsWind``, gets the
``env=custom`` default, ``conf/algo/ddpg.yaml`` alone) and stage, in one run on one machine:

- ``GFLOP/upd``: the floating-point operations of one gradient update (critic step, the actor step
  every ``actor_update_interval``-th update, averaged, the soft update), counted by
  ``torch.utils.flop_counter.FlopCounterMode`` (matrix products, forward and backward: the work
  that scales with the networks and the batch);
- ``upd/s loop``: updates per second of the whole stage loop (collector, replay buffer, update);
- ``upd/s update``: of the update alone, on batches sampled from the loop's buffer;
- ``loop %`` and ``update %``: the achieved FLOP rate (``GFLOP/upd x upd/s``) as a share of a plain
  ``B x h @ h x h`` matmul's rate at the critic's batch and width, measured in the same run.

Medians of ``--repeats`` runs. The threads are torch's (``--threads`` to set them).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import torch
from omegaconf import OmegaConf
from torch.utils.flop_counter import FlopCounterMode

from envs import get_problem
from envs.custom import load_problem_class
from ras_torchrl.config import load_group
from ras_torchrl.learner import stage_network
from ras_torchrl.networks import StageNetworks
from ras_torchrl.trainer import StageTrainer

CONF = Path(__file__).resolve().parents[1] / "conf"


def algo_config(problem: str, stage: str, updates: int):
    """The problem's default ``algo`` node, with ``updates`` updates of ``stage`` and no stop rule."""
    cfg = load_group(CONF / "algo" / "ddpg.yaml")
    tuned = OmegaConf.load(CONF / "tuned" / f"ddpg_{'custom' if ':' in problem else problem}.yaml")
    if "algo" in tuned:
        cfg = OmegaConf.merge(cfg, tuned.algo)
    cfg.stages[stage].updates = updates
    cfg.collector.init_random_frames = cfg.stages[stage].batch_size
    cfg.train.checkpoint_interval = cfg.train.eval_interval = 10**9
    cfg.train.stop.patience = None
    return cfg


def make_problem(problem: str):
    """A built-in problem by name, or a user problem's class ``module:Class`` at its defaults."""
    return load_problem_class(problem)() if ":" in problem else get_problem(problem)


def make_trainer(problem: str, stage: str, updates: int, run_dir: str) -> StageTrainer:
    p, cfg = make_problem(problem), algo_config(problem, stage, updates)
    h_value = None
    if stage == "V":  # a fresh stage-H network labels H_g: the cost, not the values, matters here
        h_value = StageNetworks(p, stage_network(cfg, "H")).eval().value()
    return StageTrainer(p, stage, cfg, run_dir, h_value=h_value)


def flops_per_update(trainer: StageTrainer, n: int = 4) -> float:
    """The FLOPs of ``n`` consecutive updates (actor steps included as often as in training) / n."""
    batch = trainer.batch()
    with FlopCounterMode(display=False) as counter:
        for i in range(n):
            trainer.learner.update(batch, i)
    return counter.get_total_flops() / n


def update_rate(trainer: StageTrainer, n: int) -> float:
    """Updates per second of :meth:`Learner.update` alone, a fresh batch (:meth:`StageTrainer.batch`) each."""
    batches = [trainer.batch() for _ in range(n)]
    start = time.perf_counter()
    for i, batch in enumerate(batches):
        trainer.learner.update(batch, i)
    return n / (time.perf_counter() - start)


def matmul_rate(batch: int, width: int, seconds: float = 1.0) -> float:
    """FLOP/s of ``[batch, width] @ [width, width]`` (float32), the median of ten timings."""
    a, b = torch.randn(batch, width), torch.randn(width, width)
    reps = max(1, int(seconds * 1e10 / (2 * batch * width * width) / 10))
    times = []
    for _ in range(10):
        start = time.perf_counter()
        for _ in range(reps):
            a @ b
        times.append((time.perf_counter() - start) / reps)
    return 2 * batch * width * width / statistics.median(times)


def measure(problem: str, stage: str, updates: int) -> dict:
    with tempfile.TemporaryDirectory() as run_dir:
        trainer = make_trainer(problem, stage, updates, run_dir)
        trainer.train()
        loop = trainer.updates / trainer.train_seconds
        return {"flops": flops_per_update(trainer), "loop": loop, "update": update_rate(trainer, updates)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problems", nargs="+", default=["double_integrator", "harvester", "vtol"])
    parser.add_argument("--stages", nargs="+", default=["H", "V", "RA"])
    parser.add_argument("--updates", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=None)
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, median of {args.repeats} runs")
    header = ("problem", "stage", "batch x width", "GFLOP/upd", "upd/s loop", "upd/s update")
    print(
        f"{header[0]:<18} {header[1]:<5} {header[2]:>13} {header[3]:>9} {header[4]:>10} {header[5]:>12}",
        end="",
    )
    print(f" {'matmul GFLOP/s':>14} {'loop %':>7} {'update %':>8}")
    for problem in args.problems:
        for stage in args.stages:
            runs = [measure(problem, stage, args.updates) for _ in range(args.repeats)]
            m = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
            cfg = algo_config(problem, stage, 1)
            batch, width = cfg.stages[stage].batch_size, stage_network(cfg, stage)["critic_hidden"][0]
            peak = matmul_rate(batch, width)
            loop, upd = m["flops"] * m["loop"] / peak, m["flops"] * m["update"] / peak
            name = problem.rpartition(":")[2]
            print(
                f"{name:<18} {stage:<5} {f'{batch} x {width}':>13} {m['flops'] / 1e9:>9.3f} "
                f"{m['loop']:>10.1f} {m['update']:>12.1f} {peak / 1e9:>14.1f} {100 * loop:>6.0f}% "
                f"{100 * upd:>7.0f}%",
                flush=True,
            )


if __name__ == "__main__":
    main()
