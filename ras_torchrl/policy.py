"""The switching policy ``pi_RAS`` (paper eq. switch, Remark 3) as a TensorDict module."""

from __future__ import annotations

import torch
from torch import nn

from envs import Problem

from .checkpoint import load_stage
from .networks import StageNetworks
from .targets import transform_hg


class SwitchingPolicy(nn.Module):
    """``pi_RAS(x) = pi_V(x)`` where ``H_g(x) <= 0`` (outside the kernel), ``pi_H(x)`` elsewhere.

    ``H_g`` is :func:`ras_torchrl.targets.transform_hg` of the stage-H value with the same
    threshold used to train stage V, so the switch and the V targets agree.
    """

    def __init__(self, problem: Problem, h_nets: StageNetworks, v_nets: StageNetworks, hg_threshold: float):
        super().__init__()
        self.problem = problem
        self.h_nets, self.v_nets = h_nets, v_nets
        self.h_value = h_nets.value()
        self.hg_threshold = float(hg_threshold)

    @classmethod
    def from_run_dir(cls, problem: Problem, h_source, v_source=None, device="cpu") -> SwitchingPolicy:
        """``pi_RAS`` from the best stage-H and stage-V checkpoints of a run directory (or of two:
        ``h_source`` and ``v_source``, each a run directory or a checkpoint file)."""
        h_nets, _ = load_stage(problem, h_source, "H", device)
        v_nets, v_ckpt = load_stage(problem, v_source or h_source, "V", device)
        return cls(problem, h_nets, v_nets, v_ckpt["hg_threshold"])

    def hg(self, x: torch.Tensor) -> torch.Tensor:
        """``H_g(x)``, shape ``x.shape[:-1]``."""
        return transform_hg(self.h_value(x).squeeze(-1), self.problem.target_margin(x), self.hg_threshold)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # the switch is discrete: gradients (e.g. of a falsifier) flow through the actors only
        use_h = (self.hg(x.detach()) > 0).unsqueeze(-1)
        return torch.where(use_h, self.h_nets.control_policy(x), self.v_nets.control_policy(x))
