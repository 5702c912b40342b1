"""TorchRL loggers from the ``logger`` config group; wandb never needs a network by default."""

from __future__ import annotations

import os
from pathlib import Path

from omegaconf import DictConfig

WANDB_MODES = ("offline", "online", "disabled")
LOGGERS = ("csv", "wandb", "none")


def make_logger(cfg: DictConfig, run_dir: Path, exp_name: str, hparams: dict | None = None):
    """TorchRL's ``get_logger`` for ``logger=csv`` (``run_dir/logs``), ``logger=wandb`` (offline
    unless ``logger.mode=online``, files under ``run_dir/wandb``), or ``None`` for ``logger=none``.

    ``hparams`` (the resolved run config) is logged once: the wandb run's config, or
    ``logs/<exp_name>/texts/hparams0.txt`` for CSV.
    """
    from torchrl.record.loggers import get_logger

    name = cfg.name
    if name not in LOGGERS:
        raise ValueError(f"unknown logger {name!r}; valid: {', '.join(LOGGERS)}")
    if name == "none":
        return None
    kwargs, log_dir = {}, Path(run_dir) / "logs"
    if name == "wandb":
        mode = os.environ.get("WANDB_MODE", cfg.mode)
        if mode not in WANDB_MODES:
            raise ValueError(f"logger.mode must be one of {WANDB_MODES}, got {mode!r}")
        os.environ.setdefault("WANDB_SILENT", "true")
        kwargs["wandb_kwargs"] = {
            "offline": mode == "offline",
            "project": cfg.project,
            "log_env_packages": False,
            **({"mode": mode} if mode == "disabled" else {}),
        }
        log_dir = Path(run_dir)
    logger = get_logger(name, str(log_dir), exp_name, **kwargs)
    if hparams:
        logger.log_hparams(flatten(hparams))
    return logger


def flatten(tree: dict, prefix: str = "") -> dict:
    """``{"a": {"b": 1}} -> {"a.b": 1}`` (lists stay values): one line per key in CSV's hparams."""
    out = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            out.update(flatten(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out
