"""Policy or value: is a learned RAS set short of the grid's because of its value or of its actor?

From the starts the grid's RAS set holds and the learned set ``{V > 0}`` misses, the RAS task's
success (the learned stage-V disturbance) of ``pi_RAS`` and of the same ``pi_RAS`` whose ``pi_V``
looks one step ahead over the box corners on the same ``V`` (``network.corners``,
:meth:`ras_torchrl.networks.StageNetworks.with_corners`). Where the lookahead succeeds from clearly
more of them, the actor limits the set, and training with the corners as candidates may lift it
(docs/ablations.md, "Policy or value: box corners as candidate actions"); where ``pi_RAS`` already
succeeds from the misses, the value is what is short.
"""

from __future__ import annotations

from collections.abc import Callable

import torch

from ..networks import StageNetworks
from ..policy import SwitchingPolicy
from ..rollout import ras_task_success, rollout

#: the corners the lookahead takes (a box of dimension 1 or 2: every control and disturbance box of
#: the 2-D and 3-D problems this runs on, but a larger one keeps its actor)
LOOKAHEAD_CORNERS = 4
#: the lookahead's success beyond ``pi_RAS``'s, from at least ``MIN_STARTS`` misses, that is reported
#: as the actor limiting the set (a warning); below it, the two differ by about their sampling noise
GAP_WARNING, MIN_STARTS = 0.1, 100
#: the overrides that train stages V and RA with the corners as candidates (the warning's advice)
CORNERS_OVERRIDES = (
    f"algo.stages.V.network.corners={LOOKAHEAD_CORNERS} algo.stages.RA.network.corners={LOOKAHEAD_CORNERS}"
)


def lookahead_networks(v_nets: StageNetworks) -> StageNetworks | None:
    """``v_nets`` whose policy also plays the control box's corners (:data:`LOOKAHEAD_CORNERS` at
    most), or ``None`` where it cannot: a Q critic, or a control box with more corners."""
    look = v_nets.with_corners(LOOKAHEAD_CORNERS)
    return look if look.lookahead and len(look.control_corners) else None


def policy_gap(
    problem,
    policy: SwitchingPolicy,
    truth: Callable[[torch.Tensor], torch.Tensor],
    starts: int,
    steps: int,
    seed: int,
    samples: int = 40_000,
) -> dict:
    """The ``policy_gap_*`` figures of ``metrics.json``: the share of ``samples`` uniform states that
    are misses (``truth`` holds them, ``{V > 0}`` does not), how many of them (at most ``starts``)
    were rolled out for ``steps`` steps, and the success of ``pi_RAS`` and of its lookahead there
    (:func:`lookahead_networks` must not be ``None``)."""
    device = next(policy.parameters()).device
    x = problem.sample(samples, generator=torch.Generator().manual_seed(seed)).to(device)
    miss = truth(x) & ~(policy.v_nets.value()(x).squeeze(-1) > 0)
    x0 = x[miss][:starts]
    out = {"policy_gap_misses": float(miss.float().mean()), "policy_gap_starts": len(x0)}
    if len(x0) == 0:
        return out
    look = lookahead_networks(policy.v_nets)
    if look is None:
        raise ValueError("policy_gap needs a value critic and a control box of at most 4 corners")
    lookahead = SwitchingPolicy(problem, policy.h_nets, look, policy.hg_threshold)
    disturbance = policy.v_nets.disturbance_policy
    for key, control in (("pi_ras", policy), ("lookahead", lookahead)):
        states = rollout(problem, x0, control, disturbance, steps)
        out[f"policy_gap_{key}"] = float(ras_task_success(problem, states).float().mean())
    return out


def actor_limits_the_set(metrics: dict) -> bool:
    """Whether the lookahead beat ``pi_RAS`` from the misses by :data:`GAP_WARNING` or more."""
    if metrics.get("policy_gap_starts", 0) < MIN_STARTS or "policy_gap_lookahead" not in metrics:
        return False
    return metrics["policy_gap_lookahead"] - metrics["policy_gap_pi_ras"] >= GAP_WARNING
