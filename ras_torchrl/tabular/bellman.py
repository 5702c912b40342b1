"""One Bellman backup for the three value functions of PROBLEMS.md, parameterized by a target rule.

Every stage is ``W(x) = min(cap(x), max(floor(x), disc(max_u min_d W(f(x, u, d)))))``, the backup
``ras_torchrl.reachability.bellman_target`` that the RL targets use too (cap = avoid, floor = reach):

- stage H (eq. hbellman), in *margin form*: ``cap = gbar``, no floor, ``disc(q) = gamma*q`` for
  ``q < 0`` and ``q`` for ``q >= 0``. Its fixed point ``H_margin`` is positive inside the kernel AS
  (there it is the worst-case minimum of ``gbar`` along the trajectory) and equals ``H`` outside:
  ``H = min(H_margin, 0)`` solves eq. hbellman exactly, because ``min(., 0)`` commutes with the
  monotone ``max_u min_d``. ``H`` itself is identically 0 on AS, so interpolating it carries no
  information inside the set and a semi-Lagrangian scheme erodes the kernel (numerical
  diffusion); ``H_margin`` is Lipschitz across the boundary and does not have that problem.
- stage V (eq. vValue): ``cap = l``, ``floor = H_g``, ``disc(q) = gamma*q``.
- RA baseline (LCRL): ``cap = l``, ``floor = g``, ``disc(q) = gamma*q``.

Successor values are ``min(interp(W)(f), cap(f))`` (every value function is ``<= cap``
pointwise, so this only removes interpolation error) and a successor beyond a non-periodic
face of the grid gets ``min(., -distance)``, a failure.
"""

from __future__ import annotations

import dataclasses
import math

import torch

from ..reachability import bellman_target
from .grid import Grid, Stencil, stencil


@dataclasses.dataclass(frozen=True)
class TargetRule:
    """What distinguishes H, V and V_RA: the cap and floor of the backup and how it discounts."""

    name: str
    cap: torch.Tensor  # at the nodes, shape grid.shape
    cap_fn: object  # the same margin as a batched function of states, for successors
    floor: torch.Tensor | None  # at the nodes, or None
    gamma: float
    undiscounted: str | None  # "positive" for the margin form of stage H, see ``bellman_target``
    start_from_above: bool  # iterate down from cap (greatest fixed point) or up from min(cap, floor)

    def apply(self, q: torch.Tensor) -> torch.Tensor:
        """``min(cap, max(floor, disc(q)))`` at the nodes, for ``q = max_u min_d W(f)``."""
        floor = q.new_tensor(-math.inf) if self.floor is None else self.floor
        return bellman_target(self.cap, floor, q, self.gamma, self.undiscounted)

    def initial(self) -> torch.Tensor:
        return self.apply(torch.full_like(self.cap, math.inf if self.start_from_above else -math.inf))


def successor_cap(st: Stencil, cap_at_points: torch.Tensor) -> torch.Tensor:
    """The cap at successors, lowered to ``-distance`` beyond the grid's faces (leaving = failure)."""
    return torch.where(st.outside > 0, torch.minimum(cap_at_points, -st.outside), cap_at_points)


def capped_value(values: torch.Tensor, st: Stencil, cap_at_points: torch.Tensor) -> torch.Tensor:
    """``min(interp(values), cap)`` at the stencil's points, ``<= -distance`` beyond the grid."""
    return torch.minimum(st(values), successor_cap(st, cap_at_points))


def successors(problem, x: torch.Tensor, controls: torch.Tensor, disturbances: torch.Tensor) -> torch.Tensor:
    """``f(x, u, d)`` for every pair, shape ``(*batch, num_u, num_d, state_dim)``."""
    return problem.step(x[..., None, None, :], controls[:, None, :], disturbances[None, :, :])


@dataclasses.dataclass(frozen=True)
class GridGame:
    """The grid nodes' successors under all action pairs, interpolation stencils precomputed.

    Pairs ``(u, d)`` that give the same successor at every node (for the double integrator,
    ``f`` depends on ``u + d`` only) share one stencil: ``pair_to_unique`` maps the
    ``num_u * num_d`` pairs to the ``K`` distinct successors.
    """

    grid: Grid
    num_u: int
    num_d: int
    points: torch.Tensor  # (N, K, state_dim) distinct successors of each node
    stencil: Stencil  # over points
    interpolation: torch.Tensor  # the stencil as a sparse (N*K, N) matrix
    pair_to_unique: torch.Tensor  # (num_u * num_d,) long

    def successor_cap(self, cap_fn) -> torch.Tensor:
        """``cap_fn`` at the successors, ``<= -distance`` beyond the grid; shape ``(N, K)``."""
        return successor_cap(self.stencil, cap_fn(self.points))


def make_game(problem, grid: Grid, controls: torch.Tensor, disturbances: torch.Tensor) -> GridGame:
    nodes = grid.points().reshape(-1, len(grid.shape))
    nxt = successors(problem, nodes, controls, disturbances)  # (N, nu, nd, n)
    n_nodes, nu, nd, n = nxt.shape
    per_pair = nxt.reshape(n_nodes, nu * nd, n).transpose(0, 1).reshape(nu * nd, -1)
    unique, inverse = torch.unique(per_pair, dim=0, return_inverse=True)
    points = unique.reshape(-1, n_nodes, n).transpose(0, 1).contiguous()
    st = stencil(grid, points)
    return GridGame(grid, nu, nd, points, st, st.matrix(n_nodes), inverse)


def q_values(game: GridGame, values: torch.Tensor, cap_next: torch.Tensor) -> torch.Tensor:
    """``W(f(x, u, d))`` for every node and pair, shape ``(N, num_u, num_d)``; ``cap_next`` from
    ``game.successor_cap``."""
    v = (game.interpolation @ values.reshape(-1, 1)).reshape(cap_next.shape)
    v = torch.minimum(v, cap_next)
    return v.index_select(1, game.pair_to_unique).reshape(-1, game.num_u, game.num_d)


def backup(game: GridGame, rule: TargetRule, values: torch.Tensor, cap_next: torch.Tensor) -> torch.Tensor:
    """One application of the Bellman operator of ``rule`` (``max_u min_d``, the game order)."""
    q = q_values(game, values, cap_next).amin(-1).amax(-1).reshape(game.grid.shape)
    return rule.apply(q)
