"""Hydra sweeps: what each job is called, and what a whole sweep gave.

- :func:`job_identity`: a run's wandb name ``<env>_<stage>_s<seed>`` plus the overrides its sweep
  varies, its group (``logger.group``, else the sweep directory's name, else the run's) and job type.
- :class:`SweepCallback` (``hydra.callbacks`` in ``conf/config.yaml``): at the start of a multirun it
  writes the overrides the sweep varies to ``<sweep dir>/sweep.json``; at its end it writes
  ``summary.json`` and ``summary.md``: per setting of the varied overrides other than ``seed``, the
  mean and standard error over seeds of every figure of the jobs' ``metrics.json``.
"""

from __future__ import annotations

import json
import logging
import math
from pathlib import Path

from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf

from .checkpoint import atomic_write, write_json

log = logging.getLogger(__name__)

SWEEP_FILE = "sweep.json"
#: overrides that say how a job runs, not what it computes: left out of names, sweep
#: sub-directories (``hydra.job.config.override_dirname.exclude_keys``) and summary settings
HOW = (
    "resume",
    "threads",
    "device",
    "logger",
    "logger.mode",
    "logger.group",
    "logger.tags",
    "h_checkpoint",
    "v_checkpoint",
    "ra_checkpoint",
    "eval.progress_bar",
    "progress_bar",
)
#: the figures of ``summary.md`` (``summary.json`` has every numeric figure of ``metrics.json``)
CLAIMS = (
    "ras_accuracy",
    "ras_accuracy_strongest",
    "ras_success_rate",
    "ras_success_rate_strongest",
    "ra_success_rate",
    "ra_success_rate_strongest",
    "as_iou_vs_grid",
    "ras_iou_vs_grid",
    "score_H",
    "score_V",
    "score_RA",
    "train_seconds_H",
    "train_seconds_V",
    "train_seconds_RA",
)


def parse_overrides(overrides) -> dict[str, str]:
    """``["a=1", "+b=x,y"] -> {"a": "1", "b": "x,y"}`` (the key without ``+``/``~``, the value as typed)."""
    parsed = OverridesParser.create().parse_overrides(list(overrides))
    return {o.get_key_element().lstrip("+~"): o.get_value_element_as_str() for o in parsed}


def varying_keys(overrides, params: dict | None = None) -> list[str]:
    """The keys a sweep varies: its sweep overrides (``seed=0,1``, ``range(...)``, ...) and the
    sweeper's ``params`` (e.g. optuna's search space)."""
    parsed = OverridesParser.create().parse_overrides(list(overrides))
    keys = [o.get_key_element().lstrip("+~") for o in parsed if o.is_sweep_override()]
    return list(dict.fromkeys([*keys, *(params or {})]))


def read_varying(sweep_dir) -> list[str] | None:
    """The keys the sweep in ``sweep_dir`` varies (its ``sweep.json``), ``None`` if it has none."""
    file = Path(str(sweep_dir)) / SWEEP_FILE
    return json.loads(file.read_text())["varying"] if file.is_file() else None


def job_identity(cfg: DictConfig) -> dict:
    """Name, group, job type and tags of this Hydra job's run, and whether ``logger.mode`` was
    given on its command line (the wandb mode rule, :func:`ras_torchrl.logger.wandb_mode`)."""
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    hc = HydraConfig.get()
    job = parse_overrides(hc.overrides.task)
    name = f"{cfg.env.name}_{cfg.stage}_s{cfg.seed}"
    group = Path(hc.runtime.output_dir).name
    if hc.mode == RunMode.MULTIRUN:
        group = Path(hc.sweep.dir).name
        varying = read_varying(hc.sweep.dir) or []
        extra = [f"{k}={job[k]}" for k in varying if k in job and k not in (*HOW, "env", "stage", "seed")]
        name = "_".join([name, *extra])
    return {
        "name": name,
        "group": group,
        "job_type": str(cfg.stage),
        "tags": [str(cfg.env.name), str(cfg.stage), str(cfg.algo.name)],
        "mode_on_command_line": "logger.mode" in job,
    }


# ----------------------------------------------------------------- the sweep's summary
def _numbers(metrics: dict) -> dict[str, float]:
    return {
        k: float(v)
        for k, v in metrics.items()
        if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
    }


def summarise(sweep_dir: Path) -> dict:
    """Every job of ``sweep_dir`` (its ``.hydra/overrides.yaml`` and ``metrics.json``), grouped by
    the setting of the overrides the sweep varies (all, without ``sweep.json``), ``seed`` and
    :data:`HOW` left out: per group, the seeds, the
    jobs without metrics, and per figure its mean, standard error (``None`` for one seed) and values."""
    sweep_dir = Path(sweep_dir)
    varying = read_varying(sweep_dir)
    groups: dict[str, dict] = {}
    for file in sorted(sweep_dir.glob("*/.hydra/overrides.yaml"), key=lambda f: str(f)):
        job_dir = file.parent.parent
        overrides = parse_overrides(OmegaConf.to_container(OmegaConf.load(file)))
        setting = {
            k: v
            for k, v in overrides.items()
            if k not in (*HOW, "seed") and (varying is None or k in varying)
        }
        group = groups.setdefault(
            json.dumps(setting, sort_keys=True), {"setting": setting, "jobs": [], "missing": [], "values": {}}
        )
        metrics_file = job_dir / "metrics.json"
        if not metrics_file.is_file():
            group["missing"].append(job_dir.name)
            continue
        group["jobs"].append({"dir": job_dir.name, "seed": overrides.get("seed")})
        for key, value in _numbers(json.loads(metrics_file.read_text())).items():
            group["values"].setdefault(key, []).append(value)
    out = []
    for group in groups.values():
        figures = {}
        for key, values in group.pop("values").items():
            n = len(values)
            mean = sum(values) / n
            var = sum((v - mean) ** 2 for v in values) / (n - 1) if n > 1 else None
            figures[key] = {
                "mean": mean,
                "stderr": None if var is None else math.sqrt(var / n),
                "n": n,
                "values": values,
            }
        out.append({**group, "figures": figures})
    return {"sweep_dir": str(sweep_dir), "settings": out}


def summary_markdown(summary: dict) -> str:
    """``summary.md``: a table of the :data:`CLAIMS` (else of every figure) per setting: mean,
    standard error, jobs."""
    lines = [f"# Sweep summary: `{summary['sweep_dir']}`", ""]
    lines += ["Mean ± standard error over the jobs of each setting (`summary.json` has every figure).", ""]
    for group in summary["settings"]:
        setting = ", ".join(f"`{k}={v}`" for k, v in group["setting"].items()) or "(no overrides)"
        seeds = ", ".join(str(j["seed"]) for j in group["jobs"])
        lines += [f"## {setting}", "", f"{len(group['jobs'])} jobs (seeds: {seeds or 'none'})."]
        if group["missing"]:
            lines += [f"No metrics.json (failed or unfinished): {', '.join(group['missing'])}."]
        lines += ["", "| figure | mean | ± s.e. | n |", "|---|---|---|---|"]
        shown = [k for k in CLAIMS if k in group["figures"]] or sorted(group["figures"])
        for key in shown:
            if (f := group["figures"][key]) is not None:
                se = "" if f["stderr"] is None else f"{f['stderr']:.3g}"
                lines.append(f"| {key} | {f['mean']:.4g} | {se} | {f['n']} |")
        lines.append("")
    return "\n".join(lines)


def write_summary(sweep_dir: Path) -> dict:
    """``summary.json`` and ``summary.md`` in ``sweep_dir`` (see :func:`summarise`)."""
    summary = summarise(sweep_dir)
    write_json(Path(sweep_dir) / "summary.json", summary)
    atomic_write(Path(sweep_dir) / "summary.md", lambda f: f.write(summary_markdown(summary)), mode="w")
    return summary


class SweepCallback(Callback):
    """Hydra callback of every multirun (``conf/config.yaml``: ``hydra.callbacks.sweep``)."""

    def on_multirun_start(self, config: DictConfig, **kwargs) -> None:
        sweep_dir = Path(config.hydra.sweep.dir)
        sweep_dir.mkdir(parents=True, exist_ok=True)
        params = config.hydra.sweeper.get("params")
        params = OmegaConf.to_container(params, resolve=False) if params else {}
        write_json(sweep_dir / SWEEP_FILE, {"varying": varying_keys(config.hydra.overrides.task, params)})

    def on_multirun_end(self, config: DictConfig, **kwargs) -> None:
        sweep_dir = Path(config.hydra.sweep.dir)
        summary = write_summary(sweep_dir)
        log.info("sweep summary of %d settings: %s", len(summary["settings"]), sweep_dir / "summary.md")


def job_subdir(num, sweep_dir, overrides) -> str:
    """A sweep job's sub-directory (``hydra.sweep.subdir``): its number, then the overrides the
    sweep varies (``3_seed=1,algo.stages.V.tau=0.02``), ``/`` as ``_``, at most 200 characters."""
    varying = read_varying(sweep_dir) or []
    job = parse_overrides(overrides)
    label = ",".join(f"{k}={job[k]}" for k in varying if k in job and k not in HOW).replace("/", "_")
    return f"{num}_{label}"[:200] if label else str(num)


if not OmegaConf.has_resolver("ras_sweep_subdir"):
    OmegaConf.register_new_resolver("ras_sweep_subdir", job_subdir)
