"""Hydra entry point: ``python -m ras_torchrl [stage=H|V|RA|all|eval] [env=...] [algo=...]``.

The run directory is Hydra's output directory (``hydra.run.dir=...`` to choose it).
"""

from __future__ import annotations

import logging
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

import envs

log = logging.getLogger("ras_torchrl")
# the configs: ras_torchrl/conf in an installed wheel, conf/ next to the package in a checkout
_HERE = Path(__file__).resolve().parent
CONFIG_DIR = _HERE / "conf" if (_HERE / "conf").is_dir() else _HERE.parent / "conf"


@hydra.main(config_path=str(CONFIG_DIR), config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> dict:
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    if cfg.get("threads"):
        torch.set_num_threads(int(cfg.threads))
    problem = envs.get_problem(cfg.env.name, **OmegaConf.to_container(cfg.env.overrides, resolve=True))
    OmegaConf.save(cfg, run_dir / "config.yaml", resolve=True)
    if cfg.algo.name == "tabular":
        from ras_torchrl.tabular.run import run

        metrics = run(problem, cfg.algo, run_dir)
    elif cfg.algo.name == "ddpg":
        from ras_torchrl.pipeline import Pipeline

        metrics = Pipeline(cfg, problem, run_dir).run()
    else:
        raise ValueError(f"unknown algo {cfg.algo.name!r}; valid: ddpg, tabular")
    log.info("run directory: %s", run_dir)
    return metrics


if __name__ == "__main__":
    main()
