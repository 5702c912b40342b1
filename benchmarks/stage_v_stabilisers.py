"""Stage V stabilisers side by side: score against updates, one stage-V run per variant.

Every variant trains stage V from the same stage-H checkpoint, with the same seed and budget, as
its own ``python -m ras_torchrl stage=V`` process (``--parallel`` at a time, one thread each),
then the script prints the set-quality score of each evaluation (``logs/.../eval/score.csv``)
and the last-minus-best gap. A variant is a name and its Hydra overrides, e.g.

    python benchmarks/stage_v_stabilisers.py --env vtol --h-checkpoint outputs/vtol/H/<run> \\
        --updates 15000 --variants baseline twin gamma98 --out outputs/stabilisers

Re-running with the same ``--out`` only prints the table for runs that already finished.
"""

from __future__ import annotations

import argparse
import csv
import subprocess
import sys
import time
from pathlib import Path

#: the variants of the README's study; every one adds its overrides to ``--common``
VARIANTS = {
    "baseline": [],
    "margin_form": ["algo.reach_margin_form=true"],
    "twin": ["algo.network.ensemble=2"],
    "ensemble4": ["algo.network.ensemble=4"],
    "gamma98": ["algo.stages.V.gamma=0.98"],
    "batch4096": ["algo.stages.V.batch_size=4096"],
    "reach_scale10": ["algo.reach_scale=10"],
}


def read_scores(run_dir: Path) -> dict[int, float]:
    """``{updates: score}`` from a run's CSV logs (TorchRL's CSVLogger layout)."""
    files = list(run_dir.glob("logs/*/scalars/V/eval/score.csv"))
    if not files:
        return {}
    with files[0].open() as f:
        return {int(float(step)): float(value) for step, value in csv.reader(f)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="vtol")
    parser.add_argument("--h-checkpoint", required=True, help="stage-H run directory or .pt file")
    parser.add_argument("--updates", type=int, default=15000)
    parser.add_argument("--variants", nargs="+", default=["baseline", "twin"])
    parser.add_argument("--common", nargs="*", default=["algo.reach_margin_form=false"])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--parallel", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path("outputs/stabilisers"))
    parser.add_argument("--plot", type=Path, help="also draw the curves into this PNG")
    parser.add_argument("--no-run", action="store_true", help="only print (and plot) finished runs")
    args = parser.parse_args()
    unknown = set(args.variants) - set(VARIANTS)
    if unknown:
        parser.error(f"unknown variants {sorted(unknown)}; valid: {', '.join(VARIANTS)}")

    pending = [v for v in args.variants if not (args.out / v / "checkpoints" / "V_last.pt").is_file()]
    if args.no_run:
        pending = []
    running: list[tuple[str, subprocess.Popen, float]] = []
    while pending or running:
        while pending and len(running) < args.parallel:
            name = pending.pop(0)
            run_dir = args.out / name
            cmd = [
                sys.executable,
                "-m",
                "ras_torchrl",
                "stage=V",
                f"env={args.env}",
                f"seed={args.seed}",
                "threads=1",
                f"h_checkpoint={args.h_checkpoint}",
                f"algo.stages.V.updates={args.updates}",
                "progress_bar=false",
                f"hydra.run.dir={run_dir}",
                *args.common,
                *VARIANTS[name],
            ]
            run_dir.mkdir(parents=True, exist_ok=True)
            log = (run_dir / "stdout.log").open("w")
            running.append((name, subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT), time.time()))
            print(f"started {name}: {' '.join(VARIANTS[name]) or '(defaults)'}", flush=True)
        time.sleep(5)
        for item in list(running):
            name, proc, start = item
            if proc.poll() is not None:
                running.remove(item)
                status = "done" if proc.returncode == 0 else f"FAILED (rc {proc.returncode})"
                print(f"{name}: {status} in {time.time() - start:.0f} s", flush=True)

    scores = {v: read_scores(args.out / v) for v in args.variants}
    steps = sorted({s for sc in scores.values() for s in sc})
    print(f"\nstage V score (net verified fraction) against updates, {args.env}, seed {args.seed}")
    print(f"{'updates':>8} " + " ".join(f"{v:>12}" for v in args.variants))
    for s in steps:
        row = " ".join(f"{scores[v][s]:>12.3f}" if s in scores[v] else f"{'':>12}" for v in args.variants)
        print(f"{s:>8} {row}")
    best = {v: max(scores[v].values(), default=float("nan")) for v in args.variants}
    last = {v: scores[v][max(scores[v])] if scores[v] else float("nan") for v in args.variants}
    for label, row in (("best", best), ("last", last)):
        print(f"{label:>8} " + " ".join(f"{row[v]:>12.3f}" for v in args.variants))
    if args.plot:
        plot(scores, args.plot, f"{args.env}: stage V score against updates (seed {args.seed})")


def plot(scores: dict[str, dict[int, float]], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for name, sc in scores.items():
        if sc:
            steps = sorted(sc)
            ax.plot(steps, [sc[s] for s in steps], marker="o", ms=3, label=name)
    ax.axhline(0, color="k", lw=0.5)
    ax.set(xlabel="stage-V updates", ylabel="score (TP - FP) / n", title=title)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
