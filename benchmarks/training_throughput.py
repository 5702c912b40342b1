"""Training throughput of the max-min DDPG pipeline.

    python benchmarks/training_throughput.py [--repeats 3] [--problems harvester ...]

For each problem and critic (``value``, ``q``), at the problem's CPU-default sizes
(``conf/algo/ddpg.yaml`` + ``conf/tuned/ddpg_<problem>.yaml``): gradient updates per second of
the whole stage-H loop (collector, replay buffer, losses, optimizers, soft update). Medians of
``--repeats`` runs. The rate of ``pi_RAS`` itself: ``benchmarks/inference_rate.py``.

``--compile``: instead, the value-critic stage-H loop of ``--updates`` updates eager and with
``algo.compile=true`` (``torch.compile`` of the losses), end to end, compile time included:
seconds of the first update (the compile), the steady rate after it, the whole loop's time, and
the number of updates from which compiling pays off.

``--batch-sizes B [B ...]``: instead, the value-critic stage-V loop (the frozen stage-H value of a
fresh stage-H network labels ``H_g``, at the problem's sizes) with ``algo.stages.V.batch_size=B``:
its rate for each ``B``, medians of ``--repeats`` runs, and the cost per update relative to the
problem's default batch size.

``--corners N``: instead, the same stage-V loop without and with ``algo.stages.V.network.corners=N``
(the box corners as candidate actions): both rates and the cost per update of the candidates.
``--target-steps K``: the same with ``algo.stages.V.target_steps=K`` against 1 (the k-step targets).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import torch
from omegaconf import OmegaConf

from envs import PROBLEMS, get_problem
from ras_torchrl.config import load_group
from ras_torchrl.networks import StageNetworks
from ras_torchrl.trainer import StageTrainer

CONF = Path(__file__).resolve().parents[1] / "conf"


def algo_config(problem: str, critic: str, updates: int, compile_: bool = False, stage: str = "H"):
    cfg = OmegaConf.merge(
        load_group(CONF / "algo" / "ddpg.yaml"),
        OmegaConf.load(CONF / "tuned" / f"ddpg_{problem}.yaml").algo,
    )
    cfg.critic = critic
    cfg.compile = compile_
    cfg.stages[stage].updates = updates
    cfg.collector.init_random_frames = cfg.stages[stage].batch_size
    cfg.train.checkpoint_interval = 10**9
    return cfg


def loop_rate(problem: str, critic: str, updates: int) -> float:
    with tempfile.TemporaryDirectory() as run_dir:
        trainer = StageTrainer(get_problem(problem), "H", algo_config(problem, critic, updates), run_dir)
        trainer.train()
        return trainer.updates / trainer.train_seconds


def stage_v_rate(problem: str, updates: int, batch_size: int | None = None, **keys) -> float:
    """Updates per second of the value-critic stage-V loop with ``algo.stages.V.batch_size``
    (``None``: the problem's default) and the ``algo.stages.V`` keys ``keys`` (dotted names)."""
    p = get_problem(problem)
    cfg = algo_config(problem, "value", updates, stage="V")
    for key, value in keys.items():
        OmegaConf.update(cfg.stages.V, key, value)
    if batch_size is not None:
        cfg.stages.V.batch_size = cfg.collector.init_random_frames = batch_size
    h_value = StageNetworks(p, {"critic": "value", **cfg.network}).eval().value()
    with tempfile.TemporaryDirectory() as run_dir:
        trainer = StageTrainer(p, "V", cfg, run_dir, h_value=h_value)
        trainer.train()
        return trainer.updates / trainer.train_seconds


def compile_timing(problem: str, updates: int, compile_: bool) -> tuple[float, float, float]:
    """``(first update s, steady upd/s after it, whole loop s)`` of the stage-H loop."""
    with tempfile.TemporaryDirectory() as run_dir:
        trainer = StageTrainer(
            get_problem(problem), "H", algo_config(problem, "value", updates, compile_), run_dir
        )
        stamps = []
        update = trainer.learner.update

        def timed_update(batch, index):
            out = update(batch, index)
            stamps.append(time.perf_counter())
            return out

        trainer.learner.update = timed_update
        start = time.perf_counter()
        trainer.train()
        first = stamps[0] - start
        return first, (len(stamps) - 1) / (stamps[-1] - stamps[0]), time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--updates", type=int, default=300)
    parser.add_argument("--problems", nargs="+", default=list(PROBLEMS))
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--compile", action="store_true", help="eager vs torch.compile, end to end")
    mode.add_argument("--batch-sizes", type=int, nargs="+", help="stage-V rate per V batch size")
    mode.add_argument("--corners", type=int, help="stage-V rate without and with network.corners")
    mode.add_argument("--target-steps", type=int, help="stage-V rate at target_steps 1 and K")
    args = parser.parse_args()
    for key, base, value in (("network.corners", 0, args.corners), ("target_steps", 1, args.target_steps)):
        if not value:
            continue
        print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, median of {args.repeats} runs")
        print(f"{'problem':<18} {key:>16} {'V upd/s':>8} {'cost':>6}")
        for name in args.problems:
            rates = {}
            for v in (base, value):
                rates[v] = statistics.median(
                    stage_v_rate(name, args.updates, **{key: v}) for _ in range(args.repeats)
                )
            for v, rate in rates.items():
                print(f"{name:<18} {v:>16} {rate:>8.1f} {rates[base] / rate:>6.2f}", flush=True)
        return
    if args.batch_sizes:
        print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, median of {args.repeats} runs")
        print(f"{'problem':<18} {'batch_size':>12} {'V upd/s':>8} {'cost vs default':>16}")
        for name in args.problems:
            default = algo_config(name, "value", 1, stage="V").stages.V.batch_size
            rates = {
                v: statistics.median(stage_v_rate(name, args.updates, v) for _ in range(args.repeats))
                for v in sorted({default, *args.batch_sizes})
            }
            for v, rate in rates.items():
                print(f"{name:<18} {v:>12} {rate:>8.1f} {rates[default] / rate:>16.2f}", flush=True)
        return
    if args.compile:
        print(
            f"torch {torch.__version__}, {torch.get_num_threads()} threads, {args.updates} updates, stage H"
        )
        print(f"{'problem':<18} {'mode':<8} {'1st update s':>12} {'upd/s after':>12} {'loop s':>8}")
        for name in args.problems:
            rows = {m: compile_timing(name, args.updates, m == "compiled") for m in ("eager", "compiled")}
            for mode, (first, rate, total) in rows.items():
                print(f"{name:<18} {mode:<8} {first:>12.1f} {rate:>12.1f} {total:>8.1f}", flush=True)
            (fe, re_, _), (fc, rc, _) = rows["eager"], rows["compiled"]
            gain = 1 / re_ - 1 / rc  # seconds saved per update once compiled
            even = (fc - fe) / gain if gain > 0 else float("inf")
            print(f"{name:<18} compiling pays off after {even:,.0f} updates", flush=True)
        return
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, median of {args.repeats} runs")
    print(f"{'problem':<18} {'value: upd/s':>13} {'q: upd/s':>10}")
    for name in args.problems:
        rates = [
            statistics.median(loop_rate(name, c, args.updates) for _ in range(args.repeats))
            for c in ("value", "q")
        ]
        print(f"{name:<18} {rates[0]:>13.1f} {rates[1]:>10.1f}", flush=True)


if __name__ == "__main__":
    main()
