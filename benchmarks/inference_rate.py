"""Inference rate of ``pi_RAS``: the Python policy against its exported files (``stage=export``).

    python benchmarks/inference_rate.py [--problems vtol ...] [--run-dir RUN] [--batch 1024]
        [--repeats 5] [--threads 1] [--corners 4]

For each problem: calls per second with one state per call (a controller's loop; the paper reports
1,366 Hz for the harvester and 963 Hz for the VTOL on an RTX A6000 workstation) and states per
second with ``--batch`` states per call, on ``--threads`` threads (torch and ONNX Runtime), median
of ``--repeats`` runs of at least half a second each. Backends: the Python ``SwitchingPolicy`` (under
``torch.inference_mode``), the ``torch.export`` program (``pi_ras.pt2``) and ONNX Runtime
(``pi_ras.onnx``). Networks: a run's (``--run-dir``, one problem) or untrained at the problem's
default sizes (``conf/``, ``--corners``: with ``algo.network.corners``, the one-step lookahead over
the box corners); the rate does not depend on the weights.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import onnxruntime
import torch
from hydra import compose, initialize_config_dir

from envs import PROBLEMS, get_problem
from ras_torchrl.config import register
from ras_torchrl.export import export_policy
from ras_torchrl.networks import StageNetworks
from ras_torchrl.policy import SwitchingPolicy

CONF = Path(__file__).resolve().parents[1] / "conf"


def default_policy(name: str, corners: int | None = None) -> SwitchingPolicy:
    register()  # the configs' schemas
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        algo = compose("config", overrides=[f"env={name}"]).algo
    p = get_problem(name)
    config = {"critic": algo.critic, **algo.network}
    if corners is not None:
        config["corners"] = corners
    h, v = (StageNetworks(p, config).eval() for _ in range(2))
    return SwitchingPolicy(p, h, v, algo.hg_threshold)


def calls_per_second(fn, arg, min_seconds: float = 0.5) -> float:
    fn(arg)
    calls, start = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < min_seconds:
        for _ in range(50):
            fn(arg)
        calls += 50
    return calls / elapsed


def backends(policy: SwitchingPolicy, export_dir: Path, threads: int) -> dict:
    options = onnxruntime.SessionOptions()
    options.intra_op_num_threads, options.inter_op_num_threads = threads, 1
    session = onnxruntime.InferenceSession(
        str(export_dir / "pi_ras.onnx"), options, providers=["CPUExecutionProvider"]
    )
    program = torch.export.load(str(export_dir / "pi_ras.pt2")).module()
    return {
        "python": (policy, False),
        "torch.export": (program, False),
        "onnxruntime": (lambda x: session.run(None, {"state": x}), True),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problems", nargs="+", default=list(PROBLEMS), choices=list(PROBLEMS))
    parser.add_argument("--run-dir", type=Path, default=None, help="a trained run (one problem)")
    parser.add_argument("--batch", type=int, default=1024)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--corners", type=int, default=None, help="algo.network.corners (untrained networks)")
    args = parser.parse_args()
    if args.run_dir is not None and len(args.problems) != 1:
        parser.error("--run-dir needs exactly one --problems")
    torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, onnxruntime {onnxruntime.__version__}, {args.threads} thread(s), "
          f"median of {args.repeats}")  # fmt: skip
    print(f"{'problem':<18} {'backend':<13} {'1 state: Hz':>12} {f'batch {args.batch}: states/s':>24}")
    for name in args.problems:
        p = get_problem(name)
        policy = (
            SwitchingPolicy.from_run_dir(p, args.run_dir)
            if args.run_dir
            else default_policy(name, args.corners)
        )
        policy.requires_grad_(False)
        with tempfile.TemporaryDirectory() as tmp:
            export_policy(policy, Path(tmp), check_states=1000)
            x1, xb = p.sample(1), p.sample(args.batch)
            with torch.inference_mode():
                for backend, (fn, numpy_in) in backends(policy, Path(tmp), args.threads).items():
                    a1, ab = (x1.numpy(), xb.numpy()) if numpy_in else (x1, xb)
                    single = statistics.median(calls_per_second(fn, a1) for _ in range(args.repeats))
                    batched = statistics.median(calls_per_second(fn, ab) for _ in range(args.repeats))
                    print(
                        f"{name:<18} {backend:<13} {single:>12,.0f} {batched * args.batch:>24,.0f}",
                        flush=True,
                    )


if __name__ == "__main__":
    main()
