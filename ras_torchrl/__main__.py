"""Hydra entry point: ``python -m ras_torchrl [stage=H|V|RA|all|eval] [env=...] [algo=...]``.

The run directory is Hydra's output directory (``hydra.run.dir=...`` to choose it).
"""

from __future__ import annotations

import logging
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf, open_dict

import envs

from .config import validate  # also registers the config's schema (conf/*.yaml's defaults lists)
from .sweep import job_identity  # also registers the ras_sweep_subdir resolver (hydra.sweep.subdir)

log = logging.getLogger("ras_torchrl")
# the configs: ras_torchrl/conf in an installed wheel, conf/ next to the package in a checkout
_HERE = Path(__file__).resolve().parent
CONFIG_DIR = _HERE / "conf" if (_HERE / "conf").is_dir() else _HERE.parent / "conf"


def resolve_slice(cfg: DictConfig, problem: envs.Problem) -> None:
    """Check ``env.slice`` (the plane of the figures) and fill a null ``point`` with the centre of
    the sampling box."""
    plane = cfg.env.get("slice")
    if plane is None:
        return
    n, dims = problem.state_dim, list(plane.dims)
    if len(dims) != 2 or len(set(dims)) != 2 or not all(0 <= i < n for i in dims):
        raise ValueError(f"env.slice.dims must be two distinct state indices in [0, {n}), got {dims}")
    if plane.point is None:
        low, high = problem.sample_bounds
        with open_dict(cfg):
            cfg.env.slice.point = [(lo + hi) / 2 for lo, hi in zip(low, high)]
    elif len(plane.point) != n:
        raise ValueError(f"env.slice.point needs {n} numbers (one per state), got {len(plane.point)}")


def config_name(cfg: DictConfig, run_dir: Path) -> str:
    """``config.yaml``, except for ``stage=eval`` / ``export`` in a run directory that has one (the
    training config is kept): ``config_<stage>.yaml``."""
    if cfg.get("stage") in ("eval", "export", "certify") and (run_dir / "config.yaml").is_file():
        return f"config_{cfg.stage}.yaml"
    return "config.yaml"


def save_config(cfg: DictConfig, run_dir: Path) -> None:
    """The run's resolved config in the run directory (once it has passed every check)."""
    OmegaConf.save(cfg, run_dir / config_name(cfg, run_dir), resolve=True)


def check_preset(cfg: DictConfig) -> None:
    """A preset made for one problem (``preset_env``) with another ``env=`` is refused: Hydra would
    keep the command line's env and the preset's budgets without a word."""
    if cfg.get("preset_env") and cfg.preset_env != cfg.env.name:
        preset = HydraConfig.get().runtime.choices.get("experiment")
        raise ValueError(
            f"experiment={preset} is a preset for env={cfg.preset_env}, not env={cfg.env.name}: "
            f"drop env={cfg.env.name}, or the preset"
        )


@hydra.main(config_path=str(CONFIG_DIR), config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> float | None:
    """Run one configuration; returns its objective for Hydra's sweepers (``pipeline.objective``:
    the stage's best set-quality score; ``None`` for ``algo=tabular`` and ``stage=export``)."""
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    check_preset(cfg)
    validate(cfg)  # the one pass, before any work
    if cfg.get("threads") is not None:
        torch.set_num_threads(cfg.threads)
    # a registered problem, or env.problem=<module>:<Class> (env=custom), checked before any work
    problem = envs.problem_from_config(
        cfg.env.name, cfg.env.get("problem"), OmegaConf.to_container(cfg.env.overrides, resolve=True)
    )
    resolve_slice(cfg, problem)
    if cfg.algo.name == "tabular":
        from ras_torchrl.tabular.run import run

        save_config(cfg, run_dir)
        run(problem, cfg.algo, run_dir, cfg.env.get("slice"), progress=cfg.progress_bar)
        result = None
    elif cfg.algo.name == "ddpg":
        from ras_torchrl.pipeline import Pipeline, objective

        pipeline = Pipeline(cfg, problem, run_dir)  # checks the run directory first
        save_config(cfg, run_dir)
        result = objective(cfg.stage, pipeline.run(job_identity(cfg)))
    else:
        raise ValueError(f"unknown algo {cfg.algo.name!r}; valid: ddpg, tabular")
    log.info("run directory: %s", run_dir)
    return result


if __name__ == "__main__":
    main()
