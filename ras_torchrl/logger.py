"""TorchRL loggers from the ``logger`` config group; wandb never needs a network by default."""

from __future__ import annotations

import os
from pathlib import Path

from omegaconf import DictConfig

WANDB_MODES = ("offline", "online", "disabled")


def make_logger(cfg: DictConfig, run_dir: Path, exp_name: str):
    """``logger=csv`` (``run_dir/logs``), ``logger=wandb`` (offline unless ``logger.mode=online``),
    or ``logger=none``."""
    name = cfg.name
    if name == "none":
        return None
    if name == "csv":
        from torchrl.record.loggers import CSVLogger

        return CSVLogger(exp_name, log_dir=str(run_dir / "logs"))
    if name == "wandb":
        from torchrl.record.loggers import WandbLogger

        mode = os.environ.get("WANDB_MODE", cfg.mode)
        if mode not in WANDB_MODES:
            raise ValueError(f"logger.mode must be one of {WANDB_MODES}, got {mode!r}")
        os.environ.setdefault("WANDB_SILENT", "true")
        kwargs = {"mode": mode} if mode == "disabled" else {}
        return WandbLogger(
            exp_name,
            offline=mode == "offline",
            save_dir=str(run_dir),
            project=cfg.project,
            log_env_packages=False,
            **kwargs,
        )
    raise ValueError(f"unknown logger {name!r}; valid: csv, wandb, none")
