"""Reachability Bellman targets: the only thing that differs between stages H, V and RA.

All three equations of the paper (Sec. IV, PROBLEMS.md) share one form,

    y(x) = min( avoid(x), max( reach(x), gamma * max_u min_d W(f(x, u, d)) ) ),

with, per stage,

    H  (viability kernel, eq. hbellman):  avoid = gbar = min(g, l),  reach = -inf
    V  (RAS value, eq. vValue):           avoid = l,                 reach = H_g (eq. Def_Hg)
    RA (LCRL reach-avoid baseline):       avoid = l,                 reach = g
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torch import nn

STAGES = ("H", "V", "RA")
TARGET_MARGIN = ("control", "info", "target_margin")
SAFETY_MARGIN = ("control", "info", "safety_margin")


def bellman_target(avoid: torch.Tensor, reach: torch.Tensor, next_value: torch.Tensor, gamma: float):
    """``min(avoid, max(reach, gamma * next_value))``."""
    return torch.minimum(avoid, torch.maximum(reach, gamma * next_value))


def transform_hg(h: torch.Tensor, g: torch.Tensor, threshold: float) -> torch.Tensor:
    """``H_g(x) = g(x)`` where ``x`` is in the kernel (``H >= -threshold``), else ``H(x)`` (eq. Def_Hg).

    ``threshold`` absorbs the approximation error of a learned ``H``, which is 0 on the
    kernel only up to that error. ``H_g > 0`` exactly on the (numerical) kernel inside T; the
    switching policy uses the same function, so training and switching agree.
    """
    return torch.where(h >= -threshold, g, h)


class TargetRule(nn.Module):
    """``(avoid(x), reach(x))`` of a stage, read from the batch's margins at ``x``.

    Args:
        stage: ``"H"``, ``"V"`` or ``"RA"``.
        h_value: stage V only: frozen stage-H value ``x -> H(x)`` (batched, no gradient).
        hg_threshold: stage V only: kernel membership threshold of :func:`transform_hg`.
    """

    def __init__(self, stage: str, h_value: nn.Module | None = None, hg_threshold: float = 0.0):
        super().__init__()
        if stage not in STAGES:
            raise ValueError(f"unknown stage {stage!r}; valid: {', '.join(STAGES)}")
        if (stage == "V") != (h_value is not None):
            raise ValueError("stage V needs the frozen stage-H value h_value, and only stage V takes one")
        self.stage = stage
        self.h_value = h_value
        self.hg_threshold = float(hg_threshold)
        if h_value is not None:
            h_value.requires_grad_(False)

    def forward(self, td: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
        g = td.get(TARGET_MARGIN)
        l = td.get(SAFETY_MARGIN)
        if self.stage == "H":
            return torch.minimum(g, l), torch.full_like(g, -torch.inf)
        if self.stage == "RA":
            return l, g
        with torch.no_grad():
            h = self.h_value(td.get(("control", "observation"))).squeeze(-1)
        return l, transform_hg(h, g, self.hg_threshold)
