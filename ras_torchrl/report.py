"""``report.md`` of a run directory: what was learned, how good it is under each adversary, and
where it fails (PROBLEMS.md evaluation protocols). Written at the end of ``stage=eval`` (and so
of ``stage=all``); to rebuild it from a run directory's files:

    python -m ras_torchrl.report <run dir>

It links ``sets.png`` (the learned sets, with the grid's on 2-D problems) and writes next to it
``curves.png`` (each stage's score against its updates, from the CSV logs under ``logs/``) and
``counterexamples.png`` (the strongest adversary's counterexamples re-rolled: trajectories on the
env's slice plane, ``g`` and ``l`` over time).
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import torch  # noqa: E402
from omegaconf import OmegaConf  # noqa: E402

from envs import Problem, problem_from_config  # noqa: E402

from .checkpoint import run_dir_of  # noqa: E402
from .figures import draw_regions  # noqa: E402
from .rollout import first_step  # noqa: E402
from .stages import STAGES  # noqa: E402
from .verification.policy_gap import CORNERS_OVERRIDES, MIN_STARTS, actor_limits_the_set  # noqa: E402
from .verification.set_quality import TRUSTED_SUCCESS  # noqa: E402

#: columns of the adversary table: (header, metric key before the adversary suffix)
COLUMNS = (
    ("Claim 2 accuracy", "ras_accuracy"),
    ("RAS success (pi_RAS)", "ras_success_rate"),
    ("outside failure (pi_RAS)", "ras_outside_failure_rate"),
    ("RA success", "ra_success_rate"),
    ("RA reach", "ra_reach_rate"),
)
GRID_COLUMNS = (
    ("overclaims falsified", "grid_overclaim_falsified"),
    ("grid-RAS starts failed", "grid_inside_failure_rate"),
    ("outside both sets, pi_RAS succeeds", "grid_outside_success"),
)
POLICY_NAMES = {"ras": "pi_RAS", "ra": "RA policy"}


def fmt(value) -> str:
    if value is None:
        return "–"
    if isinstance(value, float):
        return f"{value:.3f}"
    return str(value)


def table(header: list[str], rows: list[list]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(fmt(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)


def suffix(name: str) -> str:
    """The metric suffix of an adversary (none for the learned one)."""
    return "" if name == "learned" else f"_{name}"


def adversary_rows(metrics: dict, columns) -> list[list]:
    names = [*metrics.get("eval_adversaries", ["learned"]), "strongest"]
    rows = []
    for name in names:
        seconds = metrics.get(f"eval_seconds_{name}")
        seconds = None if seconds is None else f"{seconds:.1f}"
        rows.append([name, *(metrics.get(key + suffix(name)) for _, key in columns), seconds])
    return rows


# ----------------------------------------------------------------- figures
def read_scalars(path: Path) -> tuple[list[float], list[float]]:
    """A TorchRL CSVLogger file: ``step,value`` lines."""
    steps, values = [], []
    with open(path, newline="") as f:
        for row in csv.reader(f):
            if len(row) == 2:
                steps.append(float(row[0]))
                values.append(float(row[1]))
    return steps, values


def curves_figure(run_dirs, path: Path) -> bool:
    """Each stage's evaluation score against its updates (``logs/*/scalars/<stage>/eval/score.csv``
    of every run directory in ``run_dirs``); ``False`` if none has CSV logs."""
    dirs = list(dict.fromkeys(Path(d).resolve() for d in run_dirs))
    files = [f for d in dirs for f in sorted(d.glob("logs/*/scalars/*/eval/score.csv"))]
    if not files:
        return False
    fig, ax = plt.subplots(figsize=(7, 4), constrained_layout=True)
    stages = [f.parent.parent.name for f in files]
    for f, stage in zip(files, stages):
        steps, values = read_scalars(f)
        label = f"stage {stage} ({STAGES[stage].set_name if stage in STAGES else stage} set)"
        if stages.count(stage) > 1:  # several runs logged into this directory: name the run
            label += f", {f.parents[3].name}"
        ax.plot(steps, values, marker=".", label=label)
    return save_curves(
        fig, ax, "gradient updates", "score (IoU with the grid x precision, or net verified fraction)", path
    )


def save_curves(fig, ax, xlabel: str, ylabel: str, path: Path) -> bool:
    """Label, grid and legend a curves plot, write it to ``path`` and close it."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def counterexamples_figure(problem: Problem, counterexamples: dict, point, dims, path: Path) -> bool:
    """Per policy: the re-rolled strongest counterexamples on the slice plane, ``g`` and ``l`` over
    time; ``False`` if there are none to plot."""
    policies = [
        k for k in POLICY_NAMES if len(counterexamples.get(k, {}).get("strongest", {}).get("states", []))
    ]
    if not policies:
        return False
    names = counterexamples["adversaries"]
    colors = {name: f"C{i}" for i, name in enumerate(names)}
    fig, axes = plt.subplots(len(policies), 3, figsize=(15, 4.5 * len(policies)), squeeze=False)
    for row, key in zip(axes, policies):
        found = counterexamples[key]["strongest"]
        states = found["states"]  # [k, T+1, n]
        which = found["adversary"][: len(states)].tolist()
        draw_regions(row[0], problem, point, dims)
        g, l = problem.target_margin(states), problem.safety_margin(states)
        # each trajectory up to its first safety violation (x: there), or over the whole horizon
        ends = first_step((l <= 0).T).tolist()
        for i, traj in enumerate(states):
            c, end = colors[names[which[i]]], ends[i] + 1
            row[0].plot(traj[:end, dims[0]], traj[:end, dims[1]], color=c, lw=1)
            row[0].plot(traj[0, dims[0]], traj[0, dims[1]], "o", color=c, ms=4)
            if end <= len(traj):
                row[0].plot(traj[end - 1, dims[0]], traj[end - 1, dims[1]], "x", color=c, ms=5)
            row[1].plot(g[i, :end], color=c, lw=0.8)
            row[2].plot(l[i, :end], color=c, lw=0.8)
        for name in sorted({names[i] for i in which}, key=names.index):
            row[0].plot([], [], color=colors[name], label=f"falsified by {name}")
        row[0].legend(fontsize=7, loc="lower left")
        row[0].set_title(f"{POLICY_NAMES[key]}: {len(states)} counterexamples (o: start, x: unsafe)")
        for ax, label in ((row[1], "target margin g"), (row[2], "safety margin l")):
            ax.axhline(0, color="k", lw=0.8)
            ax.set_xlabel("step")
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return True


def stage_stop_lines(metrics: dict) -> list[str]:
    """Why each stage ended (``algo.train.stop``), and whether it had converged."""
    lines = []
    for s in STAGES:
        reason, converged, n = (
            metrics.get(f"stop_{s}"),
            metrics.get(f"converged_{s}"),
            metrics.get(f"updates_{s}"),
        )
        if reason == "patience":
            lines.append(f"- stage {s}: stopped at update {n}: its score had stopped improving.")
        elif reason == "budget" and converged is False:
            lines.append(
                f"- stage {s}: **not converged**: it reached its budget of {n} updates while its score "
                f"was still improving (a larger `algo.stages.{s}.updates` may give a better set)."
            )
        elif reason == "budget":
            lines.append(f"- stage {s}: ran its budget of {n} updates; its score had levelled off.")
        elif reason == "time":
            seconds = metrics.get(f"budget_seconds_{s}", float("nan"))
            state = (
                "**not converged**: its score was still improving "
                "(a larger `budget.minutes` may give a better set)"
                if converged is False
                else "its score had levelled off"
            )
            lines.append(
                f"- stage {s}: stopped at update {n}, at its {seconds:.0f} s of `budget.minutes`; {state}."
            )
        if metrics.get(f"best_at_{s}") is not None:
            lines.append(f"  Its best checkpoint, the one used, is from update {metrics[f'best_at_{s}']}.")
        ran = metrics.get(f"discounts_{s}") or []
        if len(ran) > 1:
            lines.append(
                f"  It ran at gamma {', then '.join(f'{g:g}' for g in ran)} "
                f"(`algo.stages.{s}.retry_gammas`), each from the best checkpoint before it; the best "
                f"was trained at gamma {metrics[f'gamma_{s}']:g}."
            )
    if "budget_minutes" in metrics:
        skipped = metrics.get("eval_skipped_adversaries")
        spent = [
            f"{step} {metrics[f'budget_spent_{step}']:.0f} s"
            + (f" of {metrics[f'budget_seconds_{step}']:.0f}" if f"budget_seconds_{step}" in metrics else "")
            for step in ("H", "V", "RA")  # the report is written by the evaluation, before its end
            if f"budget_spent_{step}" in metrics
        ]
        lines.append(
            f"- `budget.minutes={metrics['budget_minutes']:g}`"
            + (f" (seconds spent: {', '.join(spent)})" if spent else "")
            + (f"; the evaluation had no time left for {', '.join(skipped)}." if skipped else ".")
        )
    return [*lines, ""] if lines else []


def falsifier_figure(metrics: dict, path: Path) -> bool:
    """The gradient falsifier's starts falsified after each search step, per policy; ``False`` if
    it did not run."""
    curves = {k: metrics.get(f"{k}_gradient_search_falsified") for k in POLICY_NAMES}
    curves = {k: v for k, v in curves.items() if v}
    if not curves:
        return False
    fig, ax = plt.subplots(figsize=(7, 3.5), constrained_layout=True)
    for key, counts in curves.items():
        ax.plot(range(1, len(counts) + 1), counts, marker=".", label=POLICY_NAMES[key])
    return save_curves(fig, ax, "search step (Adam)", "starts falsified", path)


def precision_warning(metrics: dict) -> str | None:
    """A warning when ``pi_RAS`` fails from more of its learned set's starts than
    :data:`TRUSTED_SUCCESS` allows, under the learned disturbance; ``None`` otherwise."""
    rate = metrics.get("ras_success_rate")
    if rate is None or rate >= TRUSTED_SUCCESS:
        return None
    return (
        f"pi_RAS fails from {1 - rate:.3f} of the starts inside its own learned RAS set, under the "
        f"learned disturbance it was trained against (success {rate:.3f} < {TRUSTED_SUCCESS}): the set "
        "claims starts its policy does not do the task from, so it is not to be trusted as it is"
    )


def baseline_lines(metrics: dict) -> list[str]:
    """Whether ``pi_RAS`` is ever worse than the RA policy from the starts its set claims."""
    worse = metrics.get("ras_fails_where_ra_succeeds_strongest")
    if worse is None:
        return []
    n = metrics.get("eval_n_inside")
    if worse:
        return [
            f"**The RA policy succeeds from {worse} of the {n} starts inside the learned RAS set where "
            "`pi_RAS` fails** (under the strongest adversary; per adversary: "
            + ", ".join(
                f"{name} {metrics.get('ras_fails_where_ra_succeeds' + suffix(name))}"
                for name in metrics.get("eval_adversaries", [])
            )
            + "). There `pi_RAS` is worse than the baseline it should beat.",
            "",
        ]
    return [
        f"From none of the {n} starts inside the learned RAS set does the RA policy succeed where "
        "`pi_RAS` fails (under any adversary).",
        "",
    ]


def policy_gap_lines(metrics: dict) -> list[str]:
    """Policy or value: whether the starts the learned set misses are the actor's or the value's."""
    if "policy_gap_misses" not in metrics:
        return []
    n, share = metrics["policy_gap_starts"], fmt(metrics["policy_gap_misses"])
    out = ["### Policy or value", ""]
    if not n:
        return out + [f"The learned RAS set misses none of the grid's sampled RAS starts ({share}).", ""]
    pi, look = fmt(metrics["policy_gap_pi_ras"]), fmt(metrics["policy_gap_lookahead"])
    line = (
        f"{share} of the sampling box lies in the grid's RAS set but not in `{{V > 0}}`. From {n} of "
        f"these starts (learned disturbance), `pi_RAS` succeeds from {pi}, and the same `pi_RAS` "
        f"looking one step ahead over the box corners on the same `V` from {look}."
    )
    if n < MIN_STARTS:
        line += f" Too few starts to tell the actor's share from the value's (fewer than {MIN_STARTS})."
    elif actor_limits_the_set(metrics):
        line += (
            " **The actor limits the set**: stages V and RA trained with the corners as candidates "
            f"(`{CORNERS_OVERRIDES}`) may lift it."
        )
    else:
        line += " The lookahead adds little: what the set misses is the value's, not the actor's."
    return out + [line, ""]


def falsifier_lines(metrics: dict, run_dir: Path) -> list[str]:
    """The gradient falsifier's search: how many steps, and whether it had stopped finding failures."""
    lines = []
    for key, label in POLICY_NAMES.items():
        counts = metrics.get(f"{key}_gradient_search_falsified")
        if not counts:
            continue
        state = (
            "**hit its cap while still searching**: a larger `eval.gradient.iterations` may find more"
            if metrics.get(f"{key}_gradient_search_capped")
            else "stopped: no new failure in its last steps (or every start falsified)"
        )
        lines.append(f"- {label}: {counts[-1]} starts falsified after {len(counts)} search steps; {state}.")
    if not lines:
        return []
    out = ["### The gradient falsifier's search", "", *lines, ""]
    if falsifier_figure(metrics, run_dir / "falsifier.png"):
        out += ["![falsified starts per search step](falsifier.png)", ""]
    return out


# ----------------------------------------------------------------- the report
def write_report(run_dir, problem: Problem, cfg, metrics: dict, counterexamples: dict | None = None) -> Path:
    """Write ``report.md`` (and ``curves.png``, ``counterexamples.png``) into ``run_dir``; the learning
    curves also come from the run directories of the evaluated checkpoints (``metrics["eval_sources"]``,
    for an evaluation of stages trained elsewhere)."""
    run_dir = Path(run_dir)
    sources = (run_dir_of(p) for p in metrics.get("eval_sources", {}).values())
    log_dirs = [run_dir, *(d for d in sources if d is not None)]
    point, dims = list(cfg.env.slice.point), tuple(cfg.env.slice.dims)
    out = [f"# {problem.name}: run report", ""]
    out += [
        f"Run directory `{run_dir}`; stage `{cfg.stage}`, seed {cfg.seed}, critic `{cfg.algo.critic}`. "
        + ", ".join(
            f"stage {s}: {metrics[f'updates_{s}']} updates" for s in STAGES if f"updates_{s}" in metrics
        )
        + ".",
        "",
        *stage_stop_lines(metrics),
        "## How good it is, under each adversary",
        "",
        f"Protocol of PROBLEMS.md: {fmt(metrics.get('eval_n_inside'))} starts inside the learned RAS "
        f"set (`V > 0`) and {fmt(metrics.get('eval_n_outside'))} outside, {fmt(metrics.get('eval_steps'))} "
        "steps; "
        "`pi_RAS` and the RA policy meet each adversary under the same rule. `strongest`: a start succeeds "
        "only if it succeeds against every adversary above it (the learned one included).",
        "",
        table(["adversary", *(h for h, _ in COLUMNS), "seconds"], adversary_rows(metrics, COLUMNS)),
        "",
    ]
    warning = precision_warning(metrics)
    out += [f'**Warning: {warning}** (the failures: "Where it fails").', ""] if warning else []
    out += baseline_lines(metrics) + falsifier_lines(metrics, run_dir)
    if "grid_overclaim_share" in metrics:
        out += [
            "### Against the grid's exact RAS set",
            "",
            f"{fmt(metrics['grid_overclaim_share'])} of the starts inside the learned RAS set lie outside "
            "the grid's (overclaims: a strong adversary should make them fail); starts inside the grid's "
            "set that `pi_RAS` fails show the learned policy's own suboptimality. "
            f"{fmt(metrics.get('grid_missed_share'))} of the starts outside the learned set lie inside the "
            "grid's (the set misses them); from the starts outside both sets, `pi_RAS` should fail, and "
            "where it succeeds the adversary is weaker than the worst case: Claim 2 counts those as errors "
            "that the exact set would make too.",
            "",
            table(
                ["adversary", *(h for h, _ in GRID_COLUMNS)],
                [r[:-1] for r in adversary_rows(metrics, GRID_COLUMNS)],
            ),
            "",
        ]
    out += ["## What was learned", ""]
    ious = [
        f"{s.set_name} IoU with the grid {fmt(metrics[f'{s.prefix}_iou_vs_grid'])}"
        for s in STAGES.values()
        if f"{s.prefix}_iou_vs_grid" in metrics
    ]
    if ious:
        out += ["; ".join(ious) + ".", ""]
    out += policy_gap_lines(metrics)
    if (run_dir / "sets.png").is_file():
        out += [
            "![learned sets](sets.png)",
            "",
            f"Learned sets on the slice through {point} (dims {list(dims)}).",
            "",
        ]
    out += certificate_lines(metrics, run_dir)
    out += ["### Learning curves", ""]
    if curves_figure(log_dirs, run_dir / "curves.png"):
        out += ["![learning curves](curves.png)", ""]
    else:
        out += [f"No CSV logs under `logs/` (this run used logger={cfg.logger.name}).", ""]
    out += ["## Where it fails", ""]
    if counterexamples is not None:
        out += failure_lines(problem, metrics, counterexamples, point, dims, run_dir)
    path = run_dir / "report.md"
    path.write_text("\n".join(out))
    return path


def certificate_lines(metrics: dict, run_dir: Path) -> list[str]:
    """``stage=certify``'s result (``certificate/``), when it ran."""
    if "certificate_certified_fraction" not in metrics:
        return []
    m = {k.removeprefix("certificate_"): v for k, v in metrics.items() if k.startswith("certificate_")}
    body = tube_lines(m) if m.get("method") == "tubes" else grid_certificate_lines(m)
    out = ["### Certified", "", *body, ""]
    if (run_dir / "certificate" / "certificate.png").is_file():
        out += ["![certificate](certificate/certificate.png)", ""]
    return out


def tube_lines(m: dict) -> list[str]:
    """What the tubes from start boxes certified (``certify.method=tubes``)."""
    entry = m.get("entry_steps_median")
    return [
        f"Tubes from {m['starts']} small start boxes inside the learned RAS set, bounded over {m['steps']} "
        "steps against every disturbance sequence (docs/certification.md, 'Tubes from start boxes'): "
        f"{fmt(m['certified_fraction'])} of the boxes do the RAS task with no horizon, "
        f"{fmt(m['horizon_fraction'])} over the horizon, and {fmt(m['entry_fraction'])} reach T safely"
        + (f" (median {entry:.0f} steps)" if entry is not None else "")
        + f"; {m['seconds']:.0f} s. The boxes: `certificate/`."
    ]


def grid_certificate_lines(m: dict) -> list[str]:
    """What the grid of cells certified (``certify.method=grid``)."""
    return [
        f"A sound certificate (docs/certification.md) covers {fmt(m['certified_fraction'])} of the learned "
        f"RAS set: every state of its {fmt(m['certified_volume'])} of certified volume does the RAS task "
        f"against every disturbance sequence, reaching the certified invariant set within {m['step_bound']} "
        f"steps. Undecided inside the learned set: {fmt(m['undecided_volume'])}; falsified (cells holding a "
        f"counterexample): {fmt(m['falsified_volume'])}; {m['cells']} cells, {m['seconds']:.0f} s. Boxes and "
        "levels: `certificate/`."
    ]


def failure_lines(
    problem: Problem, metrics: dict, counterexamples: dict, point, dims, run_dir: Path
) -> list[str]:
    """The counterexamples found inside the learned RAS set, per policy and adversary, and their
    figure (``counterexamples.png``)."""
    names = [*counterexamples["adversaries"], "strongest"]
    rows = [
        [label, *(len(counterexamples[key][n]["x0"]) for n in names)]
        for key, label in POLICY_NAMES.items()
        if key in counterexamples
    ]
    out = [
        "Counterexamples: starts inside the learned RAS set that fail, per adversary (all stored in "
        "`counterexamples.pt`: start state and disturbance sequence, replayable with "
        "`ras_torchrl.verification.attack.OpenLoop`).",
        "",
        table(["policy", *names], rows),
        "",
    ]
    if counterexamples_figure(problem, counterexamples, point, dims, run_dir / "counterexamples.png"):
        out += [
            "![counterexamples](counterexamples.png)",
            "",
            "The first strongest-adversary counterexamples, re-rolled with their exact disturbance "
            f"sequences, on the slice plane (dims {list(dims)}; other coordinates move freely in higher "
            "dimensions) and their margins over time.",
            "",
        ]
    elif not metrics.get("eval_n_inside"):
        out += ["The learned RAS set is empty: no start inside it to falsify.", ""]
    else:
        out += [
            "No counterexample: every start inside the learned RAS set succeeded against every adversary.",
            "",
        ]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description="Rebuild report.md of a run directory from its files.")
    parser.add_argument("run_dir", type=Path)
    args = parser.parse_args()
    # the evaluation's own config where it ran after training (ras_torchrl.__main__.config_name)
    name = "config_eval.yaml" if (args.run_dir / "config_eval.yaml").is_file() else "config.yaml"
    cfg = OmegaConf.load(args.run_dir / name)
    problem = problem_from_config(
        cfg.env.name, cfg.env.get("problem"), OmegaConf.to_container(cfg.env.overrides)
    )
    metrics = json.loads((args.run_dir / "metrics.json").read_text())
    cx = args.run_dir / "counterexamples.pt"
    counterexamples = torch.load(cx, weights_only=True) if cx.is_file() else None
    print(write_report(args.run_dir, problem, cfg, metrics, counterexamples))


if __name__ == "__main__":
    main()
