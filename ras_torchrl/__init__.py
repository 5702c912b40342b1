"""ras_torchrl: robust Reach-Avoid-Stay control with two-step max-min deep RL.

``ras_torchrl.load(run_dir)`` gives a trained run's problem, ``pi_RAS`` and stage values
(:mod:`ras_torchrl.trained`); ``python -m ras_torchrl`` trains and evaluates (README.md).
"""

__version__ = "0.2.0.dev0"


def load(run_dir, device: str = "cpu"):
    """The trained run in ``run_dir``: :func:`ras_torchrl.trained.load`."""
    from .trained import load as _load

    return _load(run_dir, device)


__all__ = ["__version__", "load"]
