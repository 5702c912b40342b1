"""Policy or value (``eval.policy_gap``): the misses of a learned set under ``pi_RAS`` and under its
one-step lookahead over the box corners."""

import pytest
import torch
from torch import nn

from envs import get_problem
from ras_torchrl.networks import StageNetworks
from ras_torchrl.policy import SwitchingPolicy
from ras_torchrl.report import policy_gap_lines
from ras_torchrl.rollout import ras_task_success, rollout
from ras_torchrl.verification.policy_gap import actor_limits_the_set, lookahead_networks, policy_gap

NET = {"critic": "value", "actor_hidden": [16, 16], "critic_hidden": [32, 32], "activation": "silu"}


def sloped_policy(p):
    """Untrained stages whose critics have a slope: V > 0 on part of the box, and a lookahead whose
    choice varies between states."""
    torch.manual_seed(0)
    h, v = (StageNetworks(p, NET).eval().requires_grad_(False) for _ in range(2))
    for nets in (h, v):
        nn.init.normal_(nets.critic.module.net[-1].weight)
    return SwitchingPolicy(p, h, v, 0.0)


def test_policy_gap_rolls_out_the_misses_under_both_policies():
    p = get_problem("double_integrator")
    pi = sloped_policy(p)
    truth = lambda x: x[:, 1].abs() < 4  # noqa: E731  (a stand-in for the grid's set)
    gap = policy_gap(p, pi, truth, starts=64, steps=30, seed=3, samples=4000)
    x = p.sample(4000, generator=torch.Generator().manual_seed(3))
    miss = truth(x) & ~(pi.v_nets.value()(x).squeeze(-1) > 0)
    assert gap["policy_gap_misses"] == miss.float().mean().item() and 0 < gap["policy_gap_misses"] < 1
    x0 = x[miss][:64]
    assert gap["policy_gap_starts"] == len(x0) == 64
    look = pi.v_nets.with_corners(4)
    assert look.lookahead and not pi.v_nets.lookahead  # a copy: the run's networks are unchanged
    assert not torch.equal(look.control_policy(x0), pi.v_nets.control_policy(x0))
    for key, v_nets in (("pi_ras", pi.v_nets), ("lookahead", look)):
        control = SwitchingPolicy(p, pi.h_nets, v_nets, 0.0)
        states = rollout(p, x0, control, pi.v_nets.disturbance_policy, 30)
        assert gap[f"policy_gap_{key}"] == ras_task_success(p, states).float().mean().item()
    # a set that misses nothing: no rollouts
    none = policy_gap(p, pi, lambda x: torch.zeros(len(x), dtype=torch.bool), 64, 30, 3, 4000)
    assert none == {"policy_gap_misses": 0.0, "policy_gap_starts": 0}


def test_the_actor_is_blamed_only_for_a_clear_gap_from_enough_starts():
    base = {"policy_gap_misses": 0.1, "policy_gap_starts": 500, "policy_gap_pi_ras": 0.4}
    assert actor_limits_the_set({**base, "policy_gap_lookahead": 0.8})
    assert "**The actor limits the set**" in "".join(policy_gap_lines({**base, "policy_gap_lookahead": 0.8}))
    assert not actor_limits_the_set({**base, "policy_gap_lookahead": 0.45})
    assert "the value's, not the actor's" in "".join(policy_gap_lines({**base, "policy_gap_lookahead": 0.45}))
    assert not actor_limits_the_set({**base, "policy_gap_starts": 20, "policy_gap_lookahead": 0.9})
    few = {**base, "policy_gap_starts": 20, "policy_gap_lookahead": 0.9}
    assert "Too few starts" in "".join(policy_gap_lines(few))


def test_no_lookahead_no_diagnostic():
    """A Q critic, or a control box of more than 4 corners (the VTOL's 4-D thrusts), cannot look
    ahead over the control corners: the diagnostic is not run rather than blame the value."""
    p = get_problem("double_integrator")
    assert lookahead_networks(StageNetworks(p, NET)) is not None
    assert lookahead_networks(StageNetworks(p, {**NET, "critic": "q"})) is None
    vtol = get_problem("vtol")
    assert lookahead_networks(StageNetworks(vtol, NET)) is None
    pi = SwitchingPolicy(vtol, StageNetworks(vtol, NET), StageNetworks(vtol, NET), 0.0)
    with pytest.raises(ValueError, match="4 corners"):
        policy_gap(vtol, pi, lambda x: torch.ones(len(x), dtype=torch.bool), 8, 5, 0, 100)
