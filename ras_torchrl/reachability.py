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
