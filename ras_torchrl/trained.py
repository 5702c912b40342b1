"""A trained run directory one call away: ``ras_torchrl.load(run_dir)``.

>>> run = ras_torchrl.load("outputs/double_integrator/all/<time>")   # doctest: +SKIP
>>> run.pi_ras(states)             # actions of pi_RAS (eq. switch), numpy in, numpy out
>>> run.H(states), run.H_g(states), run.V(states)
>>> run.rollout(states, adversary="bang_bang")

The problem is rebuilt from the run's own ``config.yaml`` (its ``env.overrides`` and, for a user
problem, its ``env.problem`` class), and the networks are the run's best stage-H and stage-V
checkpoints (or those its ``h_checkpoint`` / ``v_checkpoint`` pointed at).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from omegaconf import OmegaConf

from envs import Problem, problem_from_config

from .checkpoint import CheckpointError
from .export import MonitoredValues
from .policy import SwitchingPolicy
from .rollout import ras_task_success, rollout
from .verification.attack import bang_bang

#: disturbances :meth:`TrainedRun.rollout` can play
ADVERSARIES = ("learned", "bang_bang", "center")


class TrainedRun:
    """The problem, ``pi_RAS`` and the stage values of a trained run directory.

    Every method takes states as a numpy array or a tensor, of shape ``(n,)`` or ``(B, n)``, and
    answers in the same kind. ``H`` is the stage-H critic in margin form (its sign is the
    kernel's; the paper's ``H`` is ``min(H, 0)``), ``H_g`` eq. Def_Hg, ``V`` the stage-V value.
    """

    def __init__(self, run_dir: Path, config, problem: Problem, policy: SwitchingPolicy):
        self.run_dir, self.config, self.problem, self.policy = Path(run_dir), config, problem, policy
        self.values = MonitoredValues(policy)
        self.device = next(policy.v_nets.parameters()).device

    def _states(self, x) -> torch.Tensor:
        """``x`` (numpy or torch, ``(n,)`` or ``(B, n)``) as a float32 tensor on the run's device."""
        t = torch.as_tensor(np.asarray(x) if not isinstance(x, torch.Tensor) else x, dtype=torch.float32)
        if t.shape[-1] != self.problem.state_dim or t.ndim not in (1, 2):
            raise ValueError(
                f"states of {self.problem.name} have shape (n,) or (B, n) with n = "
                f"{self.problem.state_dim}, got {tuple(t.shape)}"
            )
        return t.to(self.device)

    def _apply(self, fn, x):
        t = self._states(x)
        with torch.no_grad():
            out = fn(t.unsqueeze(0) if t.ndim == 1 else t)
        out = out.squeeze(0) if t.ndim == 1 else out
        return out if isinstance(x, torch.Tensor) else out.cpu().numpy()

    def pi_ras(self, x):
        """``pi_RAS(x)``: ``pi_H`` where ``H_g(x) > 0``, ``pi_V`` elsewhere (actions ``(B, m_u)``)."""
        return self._apply(self.policy, x)

    def H(self, x):
        return self._apply(lambda t: self.values(t)[0], x)

    def H_g(self, x):
        return self._apply(lambda t: self.values(t)[1], x)

    def V(self, x):
        return self._apply(lambda t: self.values(t)[2], x)

    def disturbance(self, adversary: str = "learned", seed: int = 0):
        """A disturbance policy: the learned stage-V one, a random box vertex every step, or the
        box's centre."""
        p = self.problem
        if adversary == "learned":
            return self.policy.v_nets.disturbance_policy
        if adversary == "bang_bang":
            return bang_bang(p, torch.Generator().manual_seed(seed))
        if adversary == "center":
            mid = (p.disturbance_low + p.disturbance_high) / 2
            return lambda x: mid.to(x).expand(*x.shape[:-1], p.disturbance_dim)
        raise ValueError(f"unknown adversary {adversary!r}; valid: {', '.join(ADVERSARIES)}")

    def rollout(self, x0, adversary: str = "learned", steps: int | None = None, seed: int = 0):
        """States ``(steps + 1, B, n)`` of ``pi_RAS`` from ``x0`` against ``adversary`` (default
        horizon: the run's ``eval.steps``), and whether each does the RAS task ``(B,)``."""
        steps = int(self.config.eval.steps if steps is None else steps)
        d = self.disturbance(adversary, seed)
        x = self._states(x0)
        with torch.no_grad():
            states = rollout(self.problem, x.unsqueeze(0) if x.ndim == 1 else x, self.policy, d, steps)
            success = ras_task_success(self.problem, states)
        return (
            (states, success)
            if isinstance(x0, torch.Tensor)
            else (states.cpu().numpy(), success.cpu().numpy())
        )


def _source(configured, run_dir: Path) -> Path:
    """Where a stage came from: the run directory, or its ``<stage>_checkpoint`` (a relative one is
    relative to the directory the run was started from, Hydra's ``runtime.cwd``)."""
    if not configured:
        return run_dir
    path = Path(configured)
    hydra_file = run_dir / ".hydra" / "hydra.yaml"
    if not path.is_absolute() and not path.exists() and hydra_file.is_file():
        path = Path(OmegaConf.load(hydra_file).hydra.runtime.cwd) / path
    return path


def load(run_dir, device: str = "cpu") -> TrainedRun:
    """The trained run in ``run_dir`` (a directory of ``stage=all``, or of ``stage=V`` whose stage H
    is found through its ``h_checkpoint``); see :class:`TrainedRun`."""
    run_dir = Path(run_dir)
    config_file = run_dir / "config.yaml"
    if not config_file.is_file():
        raise CheckpointError(f"{run_dir} is not a run directory: it has no config.yaml")
    cfg = OmegaConf.load(config_file)
    problem = problem_from_config(
        cfg.env.name, cfg.env.get("problem"), OmegaConf.to_container(cfg.env.overrides, resolve=True)
    )
    h_source = _source(cfg.get("h_checkpoint"), run_dir)
    v_source = _source(cfg.get("v_checkpoint"), run_dir)
    policy = SwitchingPolicy.from_run_dir(problem, h_source, v_source, device=device).eval()
    return TrainedRun(run_dir, cfg, problem, policy)
