"""Run loggers from the ``logger`` config group: CSV scalars, and a wandb run per job on top.

``logger=csv`` writes TorchRL's CSV scalars under ``<run dir>/logs`` (the report's learning curves
read them). ``logger=wandb`` writes the same CSV files and one wandb run per job, offline by
default (files under ``<run dir>/wandb``, no network), which holds:

- the training scalars of every stage against one step axis, ``update`` (the stage's own count);
- the run's ``metrics.json`` in its summary, the figures as images, the counterexamples as a
  table, and ``report.md``, ``metrics.json``, ``config.yaml`` and ``export/`` as one artifact;
- a name ``<env>_<stage>_s<seed>`` (plus the overrides a sweep varies), a group (the sweep, or
  the run), the stage as job type, and tags.

The wandb mode is, first to last: ``logger.mode`` given on the command line, then ``WANDB_MODE``
in the environment (its legacy names ``dryrun`` and ``run`` mean ``offline`` and ``online``), then
``logger.mode`` of the config (``offline``). The run is finished when its job ends, with exit code
1 after an exception; ``resume=true`` continues the same wandb run (its id is kept in
``<run dir>/wandb_run.json``).
"""

from __future__ import annotations

import json
import logging
import os
import re
import secrets
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from .checkpoint import write_json

log = logging.getLogger(__name__)

WANDB_MODES = ("offline", "online", "disabled")
#: ``WANDB_MODE`` values that wandb (and TorchRL, which sets ``dryrun``) use for the same modes
MODE_ALIASES = {"dryrun": "offline", "run": "online"}
LOGGERS = ("csv", "wandb", "none")
#: the figures of a run directory logged as images
FIGURES = ("sets", "curves", "counterexamples", "falsifier", "certificate/certificate")
#: the files of a run directory in its results artifact (``export/`` too, when there)
RESULT_FILES = ("report.md", "metrics.json", "config.yaml", "config_eval.yaml", "ras_torchrl.log")


def wandb_mode(configured: str, on_command_line: bool, environ=os.environ) -> str:
    """The wandb mode by the rule of this module's docstring; a bad value is refused by name."""
    env = environ.get("WANDB_MODE")
    if on_command_line or not env:
        mode, source = configured, "logger.mode"
    else:
        mode, source = MODE_ALIASES.get(env, env), "WANDB_MODE"
    if mode not in WANDB_MODES:
        raise ValueError(f"{source} must be one of {WANDB_MODES}, got {mode!r}")
    return mode


class RunLogger:
    """What a run logs, whatever the backend; this base class (``logger=none``) logs nothing.

    A context manager: leaving it finishes the run, with exit code 1 after an exception.
    """

    def log_scalars(self, stage: str, scalars: dict, update: int) -> None:
        """``scalars`` of ``stage`` at its update count ``update``."""

    def log_scalar(self, name: str, value: float, step: int) -> None:
        """TorchRL's logger call: ``name`` is ``<stage>/<key>``."""
        stage, _, key = name.partition("/")
        self.log_scalars(stage, {key: value}, step)

    def log_results(self, run_dir: Path, problem, metrics: dict) -> None:
        """What a finished run directory holds (metrics, figures, counterexamples, files)."""

    def finish(self, exit_code: int = 0) -> None:
        """End the run (its files are complete)."""

    def __enter__(self) -> RunLogger:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.finish(0 if exc_type is None else 1)


class CSVRunLogger(RunLogger):
    """TorchRL's CSV logger: ``<run dir>/logs/<exp_name>/scalars/<stage>/<key>.csv``."""

    def __init__(self, run_dir: Path, exp_name: str, hparams: dict | None = None):
        from torchrl.record.loggers import get_logger

        self.csv = get_logger("csv", str(Path(run_dir) / "logs"), exp_name)
        if hparams:
            self.csv.log_hparams(flatten(hparams))

    def log_scalars(self, stage: str, scalars: dict, update: int) -> None:
        for key, value in scalars.items():
            self.csv.log_scalar(f"{stage}/{key}", float(value), step=update)


class WandbRunLogger(CSVRunLogger):
    """The CSV scalars, and one wandb run (see the module's docstring)."""

    def __init__(
        self,
        run_dir: Path,
        exp_name: str,
        hparams: dict | None,
        *,
        mode: str,
        project: str,
        name: str,
        group: str,
        job_type: str,
        tags=(),
        resume: bool = False,
        init: dict | None = None,
    ):
        import wandb

        super().__init__(run_dir, exp_name, hparams)
        self.run_dir = Path(run_dir)
        ids_path = self.run_dir / "wandb_run.json"
        ids = json.loads(ids_path.read_text()) if ids_path.is_file() else {}
        run_id = ids.get(job_type) if resume else None
        if resume and run_id is None:
            log.info("wandb: no earlier %s run in %s; this is a new wandb run", job_type, self.run_dir)
        run_id = run_id or secrets.token_hex(4)  # wandb's ids: lowercase letters and digits
        self.run = wandb.init(
            **{
                "project": project,
                "name": name,
                "group": group,
                "job_type": job_type,
                "tags": list(tags),
                "config": hparams,
                "dir": str(self.run_dir),
                "id": run_id,
                "resume": "allow",
                "mode": mode,
                "settings": wandb.Settings(silent=True, console="off", reinit="finish_previous"),
                **(init or {}),
            }
        )
        write_json(ids_path, {**ids, job_type: run_id})
        self.run.define_metric("update")
        self._stages: set[str] = set()

    def log_scalars(self, stage: str, scalars: dict, update: int) -> None:
        super().log_scalars(stage, scalars, update)
        if stage not in self._stages:
            self.run.define_metric(f"{stage}/*", step_metric="update")
            self._stages.add(stage)
        self.run.log({**{f"{stage}/{k}": float(v) for k, v in scalars.items()}, "update": update})

    def log_results(self, run_dir: Path, problem, metrics: dict) -> None:
        import wandb

        run_dir = Path(run_dir)
        self.run.summary.update(flatten(metrics))
        media = {
            f"figures/{Path(n).name}": wandb.Image(str(p))
            for n in FIGURES
            if (p := run_dir / f"{n}.png").is_file()
        }
        if (cx := run_dir / "counterexamples.pt").is_file():
            import torch

            columns, rows = counterexample_rows(problem, torch.load(cx, weights_only=True))
            media["counterexamples"] = wandb.Table(columns=columns, data=rows)
        if media:
            self.run.log(media)
        artifact = wandb.Artifact(re.sub(r"[^\w.-]", "_", f"{self.run.name}-results"), type="ras_results")
        for name in RESULT_FILES:
            if (run_dir / name).is_file():
                artifact.add_file(str(run_dir / name))
        for folder in ("export", "certificate"):
            if (run_dir / folder).is_dir():
                artifact.add_dir(str(run_dir / folder), name=folder)
        self.run.log_artifact(artifact)

    def finish(self, exit_code: int = 0) -> None:
        self.run.finish(exit_code=exit_code)


def counterexample_rows(problem, counterexamples: dict) -> tuple[list[str], list[list]]:
    """The strongest adversary's re-rolled counterexamples (``counterexamples.pt``) as table rows:
    policy, start state, the adversary that falsified it, the outcome, and the margins."""

    columns = ["policy", "start", "adversary", "outcome", "min_safety_margin", "final_target_margin"]
    rows = []
    names = counterexamples["adversaries"]
    for key in ("ras", "ra"):
        found = counterexamples.get(key, {}).get("strongest", {})
        states = found.get("states")
        if states is None or not len(states):
            continue
        l_min = problem.safety_margin(states).min(-1).values  # [k]
        g_end = problem.target_margin(states[:, -1])
        for i in range(len(states)):
            unsafe = bool(l_min[i] <= 0)
            rows.append(
                [
                    f"pi_{key.upper()}",
                    json.dumps([round(v, 4) for v in states[i, 0].tolist()]),
                    names[int(found["adversary"][i])],
                    "leaves the safe set" if unsafe else "not in the target at the end",
                    float(l_min[i]),
                    float(g_end[i]),
                ]
            )
    return columns, rows


def make_logger(
    cfg: DictConfig,
    run_dir: Path,
    exp_name: str,
    hparams: dict | None = None,
    *,
    mode_on_command_line: bool = False,
    name: str | None = None,
    group: str | None = None,
    job_type: str = "run",
    tags=(),
    resume: bool = False,
) -> RunLogger:
    """The run's logger for ``logger=csv``, ``wandb`` or ``none`` (``cfg`` is the ``logger`` node).

    ``hparams`` (the resolved run config) is logged once: the wandb run's config, and
    ``logs/<exp_name>/texts/hparams0.txt``. ``name`` and ``group`` default to ``exp_name`` and the
    run directory's name; ``logger.group`` and ``logger.tags`` of the config come first.
    """
    if cfg.name not in LOGGERS:
        raise ValueError(f"unknown logger {cfg.name!r}; valid: {', '.join(LOGGERS)}")
    if cfg.name == "none":
        return RunLogger()
    if cfg.name == "csv":
        return CSVRunLogger(run_dir, exp_name, hparams)
    init = cfg.get("init")
    init = OmegaConf.to_container(init, resolve=True) if init else {}
    return WandbRunLogger(
        run_dir,
        exp_name,
        hparams,
        mode=wandb_mode(cfg.mode, mode_on_command_line),
        project=cfg.project,
        name=name or exp_name,
        group=cfg.get("group") or group or Path(run_dir).name,
        job_type=job_type,
        tags=[*tags, *(cfg.get("tags") or [])],
        resume=resume,
        init=init,
    )


def flatten(tree: dict, prefix: str = "") -> dict:
    """``{"a": {"b": 1}} -> {"a.b": 1}`` (lists stay values): one line per key in CSV's hparams."""
    out = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            out.update(flatten(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out
