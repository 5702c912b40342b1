"""Batched closed-loop rollouts and the RAS-task check of PROBLEMS.md (evaluation protocols).

Policies are callables ``x -> action`` on batches (``(B, state_dim) -> (B, action_dim)``); a
disturbance that reacts to the control (game order ``max_u min_d``) is written as a callable
of ``x`` that computes the control itself.
"""

from __future__ import annotations

from collections.abc import Callable

import torch

Policy = Callable[[torch.Tensor], torch.Tensor]


def rollout(
    problem, x0: torch.Tensor, control_policy: Policy, disturbance_policy: Policy, steps: int
) -> torch.Tensor:
    """States ``x_0 .. x_steps`` of ``x_{t+1} = f(x_t, pi_u(x_t), pi_d(x_t))``, shape ``(steps+1, B, n)``."""
    if steps < 0:
        raise ValueError(f"steps must be >= 0, got {steps}")
    if x0.ndim != 2 or x0.shape[-1] != problem.state_dim:
        raise ValueError(f"x0 must have shape (B, {problem.state_dim}), got {tuple(x0.shape)}")
    states = [x0]
    for _ in range(steps):
        x = states[-1]
        states.append(problem.step(x, control_policy(x), disturbance_policy(x)))
    return torch.stack(states)


def ras_task_success(problem, states: torch.Tensor, min_stay: int = 1) -> torch.Tensor:
    """Whether each trajectory performs the RAS task: never ``l <= 0``, and ``g > 0`` at every step
    from some step on, to the end of the horizon.

    ``min_stay`` (>= 1) asks that this final stay in T covers at least the last ``min_stay``
    states (``min_stay=1`` is the protocol's literal reading). ``states``: ``(T + 1, B, n)``.
    """
    if not 1 <= min_stay <= states.shape[0]:
        raise ValueError(f"min_stay must be in [1, {states.shape[0]}], got {min_stay}")
    safe = (problem.safety_margin(states) > 0).all(0)
    stays = (problem.target_margin(states[-min_stay:]) > 0).all(0)
    return safe & stays


def first_step(mask: torch.Tensor) -> torch.Tensor:
    """Index of the first True along dim 0 of ``mask`` (``len(mask)`` where there is none)."""
    return torch.where(mask.any(0), mask.float().argmax(0), mask.shape[0])


def reached_target(problem, states: torch.Tensor) -> torch.Tensor:
    """Whether each trajectory enters T with ``l > 0`` at every step up to then (the RA task)."""
    g_pos = problem.target_margin(states) > 0
    first = first_step(g_pos)
    unsafe = problem.safety_margin(states) <= 0
    steps = torch.arange(states.shape[0], device=states.device)[:, None]
    return g_pos.any(0) & ~(unsafe & (steps <= first)).any(0)
