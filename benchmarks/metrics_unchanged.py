"""Does a change leave the pipeline's results unchanged to the digit?

Runs the reference runs at a base commit (a git worktree) and at the working tree, one thread
each, and compares their ``metrics.json`` key by key with exact equality (wall-clock seconds and
checkpoint paths left out). The reference runs: ``stage=all experiment=quick`` for every built-in
problem and for the double integrator at the user default (``tuned=ddpg_custom``), and the double
integrator's default ``stage=all`` (``--no-default`` skips it: ~8 min).

    python benchmarks/metrics_unchanged.py --base 63bc5a7 [--out /tmp/unchanged] [--no-default]
    python benchmarks/metrics_unchanged.py --compare BASE_RUN_DIR NEW_RUN_DIR   # two run dirs

Prints one line per run (``same`` or the keys that differ, with both values) and exits 1 if any
differs.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RUNS = {
    f"quick_{env}": ["experiment=quick", f"env={env}"] for env in ("double_integrator", "harvester", "vtol")
}
#: the user default's path (k-step targets, fresh and failed states), which the tuned files pin off
RUNS["quick_custom_double_integrator"] = ["experiment=quick", "env=double_integrator", "tuned=ddpg_custom"]
DEFAULT = {"default_double_integrator": ["env=double_integrator"]}
COMMON = ["stage=all", "threads=1", "logger=csv", "progress_bar=false"]


def ignored(key: str) -> bool:
    return "seconds" in key or key in ("eval_sources",)


def differences(base: Path, new: Path) -> dict:
    a = json.loads((base / "metrics.json").read_text())
    b = json.loads((new / "metrics.json").read_text())
    keys = sorted(k for k in set(a) | set(b) if not ignored(k))
    return {
        k: (a.get(k, "<missing>"), b.get(k, "<missing>")) for k in keys if a.get(k, None) != b.get(k, None)
    }


def run(tree: Path, args: list[str], run_dir: Path) -> None:
    env = {**os.environ, "WANDB_MODE": "disabled", "MPLBACKEND": "Agg", "OMP_NUM_THREADS": "1"}
    common = (
        COMMON
        if (tree / "ras_torchrl" / "progress.py").is_file()
        else [  # before progress_bar
            c for c in COMMON if not c.startswith("progress_bar")
        ]
        + ["algo.train.progress_bar=false", "eval.progress_bar=false"]
    )
    cmd = [sys.executable, "-m", "ras_torchrl", *args, *common, f"hydra.run.dir={run_dir}"]
    proc = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed in {tree}:\n{proc.stderr[-3000:]}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", help="the commit to compare against")
    parser.add_argument("--out", type=Path, default=Path("/tmp/metrics_unchanged"))
    parser.add_argument("--no-default", action="store_true", help="skip the double integrator's default run")
    parser.add_argument("--compare", nargs=2, type=Path, metavar=("BASE", "NEW"))
    args = parser.parse_args()
    if args.compare:
        pairs = {args.compare[1].name: tuple(args.compare)}
    else:
        if not args.base:
            parser.error("--base COMMIT (or --compare BASE NEW)")
        runs = RUNS if args.no_default else {**RUNS, **DEFAULT}
        worktree = args.out / "base_tree"
        if not worktree.is_dir():
            subprocess.run(
                ["git", "worktree", "add", "--detach", str(worktree), args.base], cwd=ROOT, check=True
            )
        pairs = {}
        for name, overrides in runs.items():
            for tree, side in ((worktree, "base"), (ROOT, "new")):
                run_dir = args.out / side / name
                if not (run_dir / "metrics.json").is_file():
                    print(f"running {name} at {side} ...", flush=True)
                    run(tree, overrides, run_dir)
            pairs[name] = (args.out / "base" / name, args.out / "new" / name)
    changed = 0
    for name, (base, new) in pairs.items():
        diff = differences(base, new)
        changed += bool(diff)
        print(f"{name}: " + ("same" if not diff else f"{len(diff)} keys differ"))
        for key, (a, b) in diff.items():
            print(f"    {key}: {a!r} -> {b!r}")
    return 1 if changed else 0


if __name__ == "__main__":
    sys.exit(main())
