"""``python -m ras_torchrl`` in a subprocess, for the tests that go through the command line."""

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: small networks and batches for smoke runs through the CLI (on top of experiment=quick)
TINY_NETS = [
    "algo.network.actor_hidden=[16]",
    "algo.network.critic_hidden=[32,32]",
    "algo.collector.num_envs=32",
    "algo.collector.frames_per_batch=256",
    "algo.collector.init_random_frames=512",
    "algo.stages.H.batch_size=128",
    "algo.stages.V.batch_size=128",
    "algo.stages.RA.batch_size=128",
]


def run_cli(args, cwd=ROOT, check=True, pythonpath=(), **kw):
    """Run the CLI with ``args`` (1 thread, no wandb, Agg plots); raise with its output on failure
    when ``check``. ``pythonpath``: folders put in front of ``PYTHONPATH`` (user problem modules)."""
    env = {**os.environ, "WANDB_MODE": "disabled", "MPLBACKEND": "Agg", "OMP_NUM_THREADS": "1"}
    if pythonpath:
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [*map(str, pythonpath), env.get("PYTHONPATH")]))
    proc = subprocess.run(
        [sys.executable, "-m", "ras_torchrl", *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        **kw,
    )
    if check and proc.returncode != 0:
        raise AssertionError(f"exit {proc.returncode}\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    return proc
