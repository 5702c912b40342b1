"""The reachability backup shared by the RL targets (``targets``) and the grid solver (``tabular``).

Torch only: ``tabular`` imports it without the RL code.
"""

from __future__ import annotations

import torch


def bellman_target(
    avoid: torch.Tensor,
    reach: torch.Tensor,
    next_value: torch.Tensor,
    gamma: float,
    undiscounted: str | None = None,
) -> torch.Tensor:
    """``min(avoid, max(reach, disc(next_value)))``; ``undiscounted`` (``"positive"``,
    ``"negative"`` or ``None``) is the side of 0 that ``disc`` leaves as it is (margin form)."""
    disc = gamma * next_value
    if undiscounted == "positive":
        disc = torch.where(next_value >= 0, next_value, disc)
    elif undiscounted == "negative":
        disc = torch.where(next_value < 0, next_value, disc)
    elif undiscounted is not None:
        raise ValueError(f"undiscounted must be 'positive', 'negative' or None, got {undiscounted!r}")
    return torch.minimum(avoid, torch.maximum(reach, disc))


def scale_reach(reach: torch.Tensor, scale: float) -> torch.Tensor:
    """``reach`` with its positive part multiplied by ``scale > 0`` (``algo.reach_scale``).

    The backup commutes with this map (monotone, sign-preserving, ``phi(gamma v) = gamma phi(v)``),
    and the sign of a reach-avoid value depends only on the signs of the margins along the
    trajectories, so ``{V > 0}`` is the same for every scale. What changes is the value of a reach
    after ``t`` steps, ``gamma^t * scale * g``: a slow reach keeps a value above the critic's noise.
    """
    if not scale > 0:
        raise ValueError(f"reach_scale must be > 0, got {scale}")
    return reach if scale == 1 else torch.where(reach > 0, scale * reach, reach)
