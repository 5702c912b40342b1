"""Playing a disturbance against a control policy, and the one-step adversaries.

- :func:`play`: a rollout of ``control`` against a disturbance, which records the sequence played
  (clipped to the box, as the dynamics do) in an :class:`Attack`: every failure it reports is a
  real counterexample, replayable with :class:`OpenLoop`.
- ``bang_bang``: a random vertex of the disturbance box at every step.
- ``worst_case``: one step of lookahead, the sampled disturbance that minimises the learned value
  of the next state (:func:`sampled_worst_case`, with :func:`switching_value`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import torch

from envs import Problem

from ..networks import box_corners
from ..progress import bar as progress_bar
from ..rollout import ras_task_success, reached_target, rollout

Policy = Callable[[torch.Tensor], torch.Tensor]


# ----------------------------------------------------------------- playing a disturbance
@dataclasses.dataclass
class Attack:
    """What one adversary did to one control policy from starts ``x0 [B, n]``."""

    success: torch.Tensor  #: ``[B]``: the RAS task done (PROBLEMS.md)
    reached: torch.Tensor  #: ``[B]``: the RA task done (T reached, safe until then)
    disturbances: torch.Tensor  #: ``[T, B, m_d]``: the sequence played (replay with :class:`OpenLoop`)
    #: a search's starts falsified after each of its steps (``gradient``), else ``None``
    history: list[int] | None = None


class OpenLoop:
    """A disturbance sequence ``[T, B, m_d]`` played one step per call (for ``rollout``)."""

    def __init__(self, sequence: torch.Tensor):
        self.sequence, self.t = sequence, 0

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        d = self.sequence[self.t]
        self.t += 1
        return d.to(x)


def play(
    problem: Problem,
    x0: torch.Tensor,
    control: Policy,
    disturbance: Policy,
    steps: int,
    desc: str = "",
    progress=False,
) -> Attack:
    """Roll ``control`` out against ``disturbance`` (a closed-loop policy or an :class:`OpenLoop`),
    recording the disturbance played (clipped to the box, as the dynamics do)."""
    played = []
    bar = progress_bar(progress, total=steps, desc=desc, leave=False)

    def recorded(x):
        d = problem.clip_disturbance(disturbance(x))
        played.append(d)
        bar.update()
        return d

    try:
        states = rollout(problem, x0, control, recorded, steps)
    finally:
        bar.close()
    d = torch.stack(played) if played else x0.new_zeros(0, len(x0), problem.disturbance_dim)
    return Attack(ras_task_success(problem, states), reached_target(problem, states), d)


# ----------------------------------------------------------------- one-step adversaries
def bang_bang(problem: Problem, generator: torch.Generator) -> Policy:
    """A random vertex of the disturbance box at every step and state."""
    low, high = problem.disturbance_low, problem.disturbance_high

    def policy(x: torch.Tensor) -> torch.Tensor:
        shape = (*x.shape[:-1], problem.disturbance_dim)
        pick = (torch.rand(shape, generator=generator) < 0.5).to(x.device)
        return torch.where(pick, high.to(x), low.to(x))

    return policy


def disturbance_vertices(problem: Problem) -> torch.Tensor:
    """The ``2^m_d`` corners of the disturbance box, shape ``(2^m_d, m_d)``."""
    return box_corners(problem.disturbance_low, problem.disturbance_high, 2**problem.disturbance_dim)


def sampled_worst_case(
    problem: Problem,
    control: Policy,
    value: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
    learned: list[Policy],
    generator: torch.Generator,
    n_random: int = 4,
) -> Policy:
    """A one-step worst case over sampled disturbances: at each state the candidate ``d`` that
    minimises ``value(x, f(x, u, d))``, with ``u = control(x)`` (the disturbance sees the control,
    game order ``max_u min_d``). Candidates: the box's vertices, the ``learned`` policies' actions
    and ``n_random`` uniform draws. ``value(x [B, n], x_next [K, B, n]) -> [K, B]``."""
    vertices = disturbance_vertices(problem)
    low, high = problem.disturbance_low, problem.disturbance_high

    def policy(x: torch.Tensor) -> torch.Tensor:
        b, m = x.shape[0], problem.disturbance_dim
        candidates = [vertices.to(x)[:, None].expand(-1, b, -1), *(pi(x)[None] for pi in learned)]
        if n_random:
            r = torch.rand(n_random, b, m, generator=generator).to(x)
            candidates.append(low.to(x) + r * (high - low).to(x))
        d = torch.cat(candidates)  # [K, B, m_d]
        worst = value(x, problem.step(x, control(x), d)).argmin(0)  # [B]
        return d[worst, torch.arange(b, device=x.device)]

    return policy


def switching_value(pi_ras, v_value: Callable) -> Callable[[torch.Tensor, torch.Tensor], torch.Tensor]:
    """``value(x, x_next)`` for :func:`sampled_worst_case`: the value ``pi_RAS`` follows from ``x``,
    H where ``x`` is in the learned kernel, else V (each network only at the states that use it)."""

    def value(x: torch.Tensor, x_next: torch.Tensor) -> torch.Tensor:
        in_kernel = pi_ras.hg(x) > 0
        out = x_next.new_empty(x_next.shape[:-1])
        out[:, in_kernel] = pi_ras.h_value(x_next[:, in_kernel]).squeeze(-1)
        out[:, ~in_kernel] = v_value(x_next[:, ~in_kernel]).squeeze(-1)
        return out

    return value
