"""Greedy policies of a tabular solution, usable at any continuous state (batched torch).

``pi_W(x) = argmax_u min_d W(f(x, u, d))`` over the solution's finite action sets, with ``W``
interpolated as in the Bellman backup (``min(interp(W), cap)``, failure beyond the grid); the
worst-case disturbance answers the control: ``d(x, u) = argmin_d W(f(x, u, d))`` (game order
``max_u min_d``). Stage H uses its margin form ``H_margin`` (same argmax as ``H = min(H_margin, 0)``
wherever that is not flat, and informative inside AS where ``H`` is identically 0).

Switching policy (eq. switch): ``pi_RAS(x) = pi_V(x) if H_g(x) <= 0 else pi_H(x)``.
"""

from __future__ import annotations

import torch

from .bellman import capped_value, successors
from .grid import stencil
from .solver import TabularSolution

#: value grid -> the margin that caps it (all value functions are <= their cap)
_CAPS = {"H_margin": "gbar", "V": "safety_margin", "V_RA": "safety_margin"}


def value_at(solution: TabularSolution, which: str, x: torch.Tensor) -> torch.Tensor:
    """``which`` (``"H_margin"``, ``"V"`` or ``"V_RA"``) at states ``x`` (``(..., state_dim)``)."""
    if which not in _CAPS:
        raise ValueError(f"which must be one of {sorted(_CAPS)}, got {which!r}")
    x = x.to(solution.grid.axes[0])
    cap = getattr(solution.problem, _CAPS[which])(x)
    return capped_value(getattr(solution, which), stencil(solution.grid, x), cap)


def in_kernel(solution: TabularSolution, x: torch.Tensor) -> torch.Tensor:
    """AS membership at any state: ``H_margin(x) > 0`` (the solver's threshold)."""
    return value_at(solution, "H_margin", x) > 0


def h_g(solution: TabularSolution, x: torch.Tensor) -> torch.Tensor:
    """``H_g(x) = g(x)`` on AS, ``H(x) = min(H_margin(x), 0)`` elsewhere (eq. Def_Hg)."""
    h = value_at(solution, "H_margin", x)
    g = solution.problem.target_margin(x.to(h))
    return torch.where(h > 0, g, h.clamp(max=0))


def _next_values(solution, which, x):
    return value_at(
        solution,
        which,
        successors(solution.problem, x.to(solution.grid.axes[0]), solution.controls, solution.disturbances),
    )


def greedy_control(solution: TabularSolution, which: str, x: torch.Tensor) -> torch.Tensor:
    """``argmax_u min_d W(f(x, u, d))``, shape ``(..., control_dim)``."""
    best = _next_values(solution, which, x).amin(-1).argmax(-1)
    return solution.controls[best]


def worst_disturbance(
    solution: TabularSolution, which: str, x: torch.Tensor, u: torch.Tensor
) -> torch.Tensor:
    """``argmin_d W(f(x, u, d))`` for the control ``u`` played at ``x``, shape ``(..., disturbance_dim)``."""
    x = x.to(solution.grid.axes[0])
    nxt = solution.problem.step(x[..., None, :], u.to(x)[..., None, :], solution.disturbances)
    return solution.disturbances[value_at(solution, which, nxt).argmin(-1)]


class GridSwitchingPolicy:
    """``pi_RAS`` of a tabular solution (eq. switch: ``pi_V`` while ``H_g(x) <= 0``, then ``pi_H``,
    both greedy on the value grids) and the worst-case disturbance against it, as two callables
    ``x -> action`` for ``ras_torchrl.rollout.rollout``. The learned one is
    ``ras_torchrl.policy.SwitchingPolicy``.

    The disturbance minimizes the value the active control maximizes, for the control actually
    played; called on the same tensor right after ``control`` it reuses that control.
    """

    def __init__(self, solution: TabularSolution):
        self.solution = solution
        self._last = None  # (x, stay, u) of the last control call

    def _decide(self, x: torch.Tensor):
        if self._last is not None and self._last[0] is x:
            return self._last[1:]
        s = self.solution
        stay = (h_g(s, x) > 0)[..., None]
        u = torch.where(stay, greedy_control(s, "H_margin", x), greedy_control(s, "V", x))
        self._last = (x, stay, u)
        return stay, u

    def control(self, x: torch.Tensor) -> torch.Tensor:
        return self._decide(x)[1]

    def disturbance(self, x: torch.Tensor) -> torch.Tensor:
        stay, u = self._decide(x)
        return torch.where(
            stay,
            worst_disturbance(self.solution, "H_margin", x, u),
            worst_disturbance(self.solution, "V", x, u),
        )
