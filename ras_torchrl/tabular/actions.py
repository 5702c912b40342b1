"""Finite control and disturbance sets for the grid game ``max_u min_d`` (paper eq. hbellman)."""

from __future__ import annotations

import itertools

import torch


def action_set(problem, agent: str, points, dtype=torch.float32, device="cpu") -> torch.Tensor:
    """A regular grid of ``points`` values per dimension over an agent's box, corners included.

    ``agent`` is ``"control"`` or ``"disturbance"``; ``points`` is an int (every dimension) or a
    sequence. Returns shape ``(num_actions, action_dim)``.
    """
    if agent not in ("control", "disturbance"):
        raise ValueError(f"agent must be 'control' or 'disturbance', got {agent!r}")
    low, high = problem._box(agent, torch.float64, "cpu")
    dim = len(low)
    pts = [int(points)] * dim if isinstance(points, int) else [int(p) for p in points]
    if len(pts) != dim or min(pts) < 2:
        raise ValueError(f"{agent} points must be >= 2 for each of {dim} dimensions (corners), got {points}")
    axes = [
        torch.linspace(float(lo), float(hi), n, dtype=torch.float64)
        for lo, hi, n in zip(low, high, pts, strict=True)
    ]
    grid = torch.tensor(list(itertools.product(*[a.tolist() for a in axes])), dtype=torch.float64)
    return grid.to(dtype=dtype, device=device)
