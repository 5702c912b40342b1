"""Reachability Bellman targets: the only thing that differs between stages H, V and RA.

All three equations of the paper (Sec. IV, PROBLEMS.md) share one form,

    y(x) = min( avoid(x), max( reach(x), disc( max_u min_d W(f(x, u, d)) ) ) ),

with, per stage,

    H  (viability kernel, eq. hbellman):  avoid = gbar = min(g, l),  reach = -inf
    V  (RAS value, eq. vValue):           avoid = l,                 reach = H_g (eq. Def_Hg)
    RA (LCRL reach-avoid baseline):       avoid = l,                 reach = g

and ``disc(q) = gamma * q`` in the paper. We learn every stage in *margin form*: the discount
applies on one side of 0 only, which keeps the zero level set (the set a stage computes) and
gives the values on the other side a margin instead of a plateau at 0:

- stage H: ``disc(q) = q`` for ``q >= 0``. The fixed point ``H_margin`` equals the paper's ``H``
  outside the kernel AS and is the worst-case margin ``min_t gbar(x_t) > 0`` inside it, so
  ``H = min(H_margin, 0)`` exactly (``min(., 0)`` commutes with the monotone ``max_u min_d``).
  The paper's ``H`` is identically 0 on AS: a learned ``H`` would classify by the sign of a
  noisy zero.
- stages V and RA: ``disc(q) = q`` for ``q < 0``. Positive values (reaching the target after
  ``t`` steps) keep their ``gamma^t``; a state that stays safe forever without reaching gets the
  closest approach ``sup_t H_g(x_t) < 0`` instead of the paper's ``gamma^t H_g(x_t) -> 0^-``, a
  plateau at 0 that covers every such state. ``{V > 0}`` is unchanged.

The margin forms have several fixed points; the right one is the greatest for H and the least
for V and RA, so critics start above (H) or below (V, RA) every value and iterate towards it
(see ``TargetRule.initial_bound``).
"""

from __future__ import annotations

import torch
from torch import nn

from .reachability import bellman_target as bellman_target  # one backup for this and the grid solver
from .reachability import scale_reach
from .stages import stage as stage_record


def transform_hg(h: torch.Tensor, g: torch.Tensor, threshold: float = 0.0) -> torch.Tensor:
    """``H_g(x) = g(x)`` where ``x`` is in the kernel (``H >= -threshold``), else ``H(x)`` (eq. Def_Hg).

    ``h`` may be the paper's ``H`` or the margin form ``H_margin`` (same sign outside AS, same
    values below 0). ``H_g > 0`` exactly on the kernel inside T; the switching policy uses this
    same function, so the V targets and the switch agree.
    """
    return torch.where(h >= -threshold, g, torch.minimum(h, torch.zeros_like(h)))


class TargetRule(nn.Module):
    """``(avoid(x), reach(x))`` of a stage, from the margins at ``x``.

    Args:
        stage: ``"H"``, ``"V"`` or ``"RA"``.
        h_value: stage V only: frozen stage-H value ``x -> H(x)`` (batched, no gradient).
        hg_threshold: stage V only: kernel membership threshold of :func:`transform_hg`.
        reach_margin_form: stages V and RA: margin form (default) or the paper's discount.
        reach_scale: stages V and RA: factor on the positive part of ``reach``
            (:func:`~ras_torchrl.reachability.scale_reach`; the set ``{V > 0}`` does not depend on it).
    """

    def __init__(
        self,
        stage: str,
        h_value: nn.Module | None = None,
        hg_threshold: float = 0.0,
        reach_margin_form: bool = True,
        reach_scale: float = 1.0,
    ):
        super().__init__()
        self.spec = stage_record(stage)
        if (self.spec.reach == "H_g") != (h_value is not None):
            raise ValueError("stage V needs the frozen stage-H value h_value, and only stage V takes one")
        self.stage = stage
        #: margin form: the side of 0 left undiscounted (see the module docstring)
        self.undiscounted = "positive" if self.spec.kernel else ("negative" if reach_margin_form else None)
        self.h_value = h_value
        self.hg_threshold = float(hg_threshold)
        self.reach_scale = float(reach_scale)  # > 0: checked with the config (ras_torchrl.config)
        if h_value is not None:
            h_value.requires_grad_(False)

    def initial_bound(self, problem, n: int = 100_000) -> float:
        """A constant above (H) or below (V, RA) the margin-form fixed point, to start the critic:
        ``max gbar`` for H; ``min(min l, min g)`` for V and RA (``H_g >= min(H, g) >= min(gbar, g)``)."""
        if self.undiscounted is None:  # the paper's discounted V: unique fixed point, start at 0
            return 0.0
        x = problem.sample(n, generator=torch.Generator().manual_seed(0))
        if self.spec.kernel:
            return float(problem.gbar(x).max())
        return float(torch.minimum(problem.safety_margin(x), problem.target_margin(x)).min())

    def largest_value(self, problem, n: int = 100_000) -> float:
        """A bound on the stage's positive values: ``max gbar`` for H (margin form), ``reach_scale
        max g`` for V and RA (``H_g <= g`` where positive)."""
        x = problem.sample(n, generator=torch.Generator().manual_seed(0))
        if self.spec.kernel:
            return float(problem.gbar(x).max())
        return self.reach_scale * float(problem.target_margin(x).max())

    def forward(
        self, x: torch.Tensor, g: torch.Tensor, l: torch.Tensor, h: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``(avoid, reach)`` at states ``x`` with target margins ``g`` and safety margins ``l``
        (``g``, ``l``: ``x.shape[:-1]``); stage V: ``h``, the stage-H value at ``x`` if it is
        known already (labelled in the replay buffer), else ``h_value(x)``."""
        avoid = torch.minimum(g, l) if self.spec.avoid == "gbar" else l
        if self.spec.reach is None:
            return avoid, torch.full_like(g, -torch.inf)
        if self.spec.reach == "g":
            return avoid, scale_reach(g, self.reach_scale)
        if h is None:
            with torch.no_grad():
                h = self.h_value(x).squeeze(-1)
        return avoid, scale_reach(transform_hg(h, g, self.hg_threshold), self.reach_scale)
