"""Max-min DDPG pieces on hand-made batches: targets, H_g, loss directions, the switch, checkpoints."""

import re

import pytest
import torch
from tensordict import TensorDict
from torch import nn

from envs import get_problem
from ras_torchrl.checkpoint import (
    CheckpointError,
    load_checkpoint,
    run_dir_of,
    save_checkpoint,
    stage_checkpoint_path,
)
from ras_torchrl.data import H_VALUE, transitions, uniform_states
from ras_torchrl.loss import MaxMinDDPGLoss, reverse_gradient
from ras_torchrl.networks import CHUNK, StageNetworks, box_corners
from ras_torchrl.policy import SwitchingPolicy
from ras_torchrl.reachability import scale_reach
from ras_torchrl.targets import TargetRule, bellman_target, transform_hg
from ras_torchrl.verification.attack import disturbance_vertices, sampled_worst_case

NET = {"actor_hidden": [16], "critic_hidden": [32, 32], "activation": "silu"}


def margins(td):
    """``(x, g, l)`` of a batch in the env's layout, the arguments of a ``TargetRule``."""
    return (
        td["control", "observation"],
        td["control", "info", "target_margin"],
        td["control", "info", "safety_margin"],
    )


def batch(problem, x, u=None, d=None, x_next=None):
    """A transition batch in the env's layout for states ``x [B, n]``."""
    B = x.shape[0]
    u = torch.zeros(B, problem.control_dim) if u is None else u
    d = torch.zeros(B, problem.disturbance_dim) if d is None else d
    x_next = problem.step(x, u, d) if x_next is None else x_next
    info = {
        "target_margin": problem.target_margin(x)[:, None],
        "safety_margin": problem.safety_margin(x)[:, None],
    }
    return TensorDict(
        {
            "control": TensorDict({"observation": x[:, None], "action": u[:, None], "info": info}, [B, 1]),
            "disturbance": TensorDict({"action": d[:, None]}, [B, 1]),
            "next": {"control": TensorDict({"observation": x_next[:, None]}, [B, 1])},
        },
        [B],
    )


def next_value(problem, nets, td):
    """The next value of the loss's one-step target while its target networks are still the online
    ones (as built, before a soft update): ``V(f(x, pi_u(x), pi_d(x)))``, or ``Q(x', pi_u(x'),
    pi_d(x'))`` at the batch's next state, the lowest member of an ensemble, ``[B, 1]``."""
    if nets.critic_type == "q":
        return nets.value()(td["next", "control", "observation"][:, 0])
    x = td["control", "observation"][:, 0]
    return nets.value()(problem.step(x, nets.control_policy(x), nets.disturbance_policy(x)))


class Const(nn.Module):
    """A stand-in value function: ``x -> c(x)`` from a lookup on the first coordinate."""

    def __init__(self, fn):
        super().__init__()
        self.fn = fn

    def forward(self, x):
        return self.fn(x)[..., None]


def test_bellman_target_rules_on_hand_made_batch():
    p = get_problem("double_integrator")
    x = torch.tensor([[0.5, 0.0], [1.5, 0.0], [3.0, 0.0], [-0.2, 4.8]])
    td = batch(p, x)
    g = torch.tensor([0.5, -0.5, -2.0, 0.8])[:, None]
    l = torch.tensor([1.5, 0.5, -1.0, 0.2])[:, None]
    torch.testing.assert_close(td["control", "info", "target_margin"], g)
    torch.testing.assert_close(td["control", "info", "safety_margin"], l)
    nxt = torch.tensor([-0.3, 0.4, 0.9, 0.1])[:, None]
    gamma = 0.9
    a, r = TargetRule("H")(*margins(td))
    torch.testing.assert_close(
        bellman_target(a, r, nxt, gamma), torch.minimum(torch.minimum(g, l), gamma * nxt)
    )
    a, r = TargetRule("RA")(*margins(td))
    torch.testing.assert_close(
        bellman_target(a, r, nxt, gamma), torch.minimum(l, torch.maximum(g, gamma * nxt))
    )
    h = Const(
        lambda x: torch.where(x[..., 0].abs() < 0.6, torch.zeros_like(x[..., 0]), -torch.ones_like(x[..., 0]))
    )
    a, r = TargetRule("V", h, hg_threshold=0.01)(*margins(td))
    hg = torch.tensor([0.5, -1.0, -1.0, 0.8])[:, None]  # H_g = g in the kernel (|x1| < 0.6), else H
    torch.testing.assert_close(r, hg)
    torch.testing.assert_close(
        bellman_target(a, r, nxt, gamma), torch.minimum(l, torch.maximum(hg, gamma * nxt))
    )
    with pytest.raises(ValueError, match="stage V needs"):
        TargetRule("V")
    with pytest.raises(ValueError, match="valid: H, V, RA"):
        TargetRule("X")


def test_reach_scale_multiplies_only_the_positive_reach():
    p = get_problem("double_integrator")
    td = batch(p, torch.tensor([[0.5, 0.0], [1.5, 0.0], [-0.2, 4.8]]))
    g = td["control", "info", "target_margin"]
    a, r = TargetRule("RA", reach_scale=10.0)(*margins(td))
    torch.testing.assert_close(r, torch.where(g > 0, 10 * g, g))
    torch.testing.assert_close(a, TargetRule("RA")(*margins(td))[0])  # the avoid term is left alone
    h = Const(lambda x: -x[..., 0].abs() + 0.6)  # kernel |x1| <= 0.6: H_g = g there, else H < 0
    _, r1 = TargetRule("V", h)(*margins(td))
    _, r10 = TargetRule("V", h, reach_scale=10.0)(*margins(td))
    torch.testing.assert_close(r10, torch.where(r1 > 0, 10 * r1, r1))
    assert (r1 < 0).any() and (r1 > 0).any()
    for bad in (0.0, -1.0):
        with pytest.raises(ValueError, match="reach_scale must be > 0"):
            scale_reach(g, bad)


def test_margin_forms_leave_one_side_undiscounted():
    avoid = torch.tensor([0.8, 0.8, -0.3, 0.8])
    nxt = torch.tensor([0.5, -0.5, 0.5, 0.9])
    reach = torch.full_like(avoid, -torch.inf)
    y = bellman_target(avoid, reach, nxt, 0.9, undiscounted="positive")
    torch.testing.assert_close(y, torch.tensor([0.5, -0.45, -0.3, 0.8]))
    y = bellman_target(avoid, reach, nxt, 0.9, undiscounted="negative")
    torch.testing.assert_close(y, torch.tensor([0.45, -0.5, -0.3, 0.8]))
    assert TargetRule("H").undiscounted == "positive" and TargetRule("RA").undiscounted == "negative"
    p = get_problem("double_integrator")
    assert TargetRule("H").initial_bound(p) == pytest.approx(1.0, abs=1e-3)  # max gbar = max g
    assert TargetRule("RA").initial_bound(p) == pytest.approx(-4.0, abs=1e-3)  # min g at |x1| = 5


def test_hg_sign_convention():
    h = torch.tensor([0.0, -0.005, -0.02, -0.5, 0.0, 0.7])  # the paper's H, or H_margin (0.7)
    g = torch.tensor([0.3, 0.2, 0.4, 0.1, -0.1, 0.9])
    hg = transform_hg(h, g, 0.01)
    torch.testing.assert_close(hg, torch.tensor([0.3, 0.2, -0.02, -0.5, -0.1, 0.9]))
    assert ((hg > 0) == ((h >= -0.01) & (g > 0))).all()
    assert (transform_hg(h, g)[h < 0] < 0).all()  # default threshold 0: outside AS, H_g = H < 0


def test_stage_v_labels_h_in_the_buffer_and_its_targets_use_the_label():
    """Stage V's transitions carry each state's stage-H value (``H_VALUE``, labelled once when they
    enter the buffer); the loss's targets from the label are those from running stage H itself,
    and with the label the stage-H network is not called again."""
    torch.manual_seed(0)
    p = get_problem("double_integrator")
    calls = []

    def kernel(x):  # |x1| <= 0.6 is the kernel: H_g = g there, H < 0 elsewhere
        calls.append(len(x))
        return 0.6 - x[..., 0].abs()

    h = Const(kernel)
    x = p.sample(256, generator=torch.Generator().manual_seed(4))
    data = batch(p, x).reshape(16, 16)  # a collector batch [num_envs, T]
    frames = transitions(data, h)
    assert calls == [256] and frames.shape == (256,)
    torch.testing.assert_close(frames.get(H_VALUE), (0.6 - x[:, :1].abs()))
    assert H_VALUE not in transitions(data).keys(True)  # stages H and RA: no label
    nets = StageNetworks(p, {"critic": "value", **NET})
    nn.init.normal_(nets.critic.module.net[-1].weight)
    loss = MaxMinDDPGLoss(nets.control, nets.disturbance, nets.critic, TargetRule("V", h), p, "value")
    with torch.no_grad():
        labelled = loss.targets(frames)
        assert calls == [256]  # the label served: no stage-H forward
        unlabelled = loss.targets(frames.exclude(H_VALUE))
    assert calls == [256, 256]
    torch.testing.assert_close(labelled, unlabelled)
    _, reach = loss.rule(*margins(frames))
    assert (reach > 0).any() and (reach < 0).any()  # both sides of the kernel are in the batch


def test_uniform_states_are_value_loss_batches_over_the_box():
    """``uniform_fraction``'s fresh states: the layout, margins and stage-H label of stored
    transitions, spread over the sampling box, and a stage's batch of both kinds."""
    torch.manual_seed(0)
    p = get_problem("double_integrator")
    h = Const(lambda x: 0.6 - x[..., 0].abs())
    fresh = uniform_states(p, 512, h, "cpu")
    x = p.sample(64, generator=torch.Generator().manual_seed(4))
    stored = transitions(batch(p, x).reshape(8, 8), h)
    assert fresh.shape == (512, 1)
    for key in fresh.keys(True, True):
        assert fresh.get(key).shape[1:] == stored.get(key).shape[1:]
    states, g, l = margins(fresh)
    torch.testing.assert_close(g, p.target_margin(states))
    torch.testing.assert_close(l, p.safety_margin(states))
    torch.testing.assert_close(fresh.get(H_VALUE), 0.6 - states[..., 0].abs())
    low, high = p.sample_low, p.sample_high
    assert ((states >= low) & (states <= high)).all()
    assert (states.amin(0) < low + 0.1 * (high - low)).all() and (
        states.amax(0) > high - 0.1 * (high - low)
    ).all()
    nets = StageNetworks(p, {"critic": "value", **NET})
    loss = MaxMinDDPGLoss(nets.control, nets.disturbance, nets.critic, TargetRule("V", h), p, "value")
    both = torch.cat([stored.select(*fresh.keys(True, True)), fresh])
    value, _ = loss.loss_value(both)
    assert torch.isfinite(value)


def test_uniform_pool_keeps_the_fresh_states_nearest_the_learned_boundary():
    """``uniform_pool``: the fresh states are the ``n`` of ``pool * n`` uniform draws with the
    smallest ``|W|``, so with ``W = 0.5 - |x1|`` they crowd the lines ``|x1| = 0.5`` on both sides."""
    torch.manual_seed(0)
    p = get_problem("double_integrator")
    w = Const(lambda x: 0.5 - x[..., 0].abs())
    plain = margins(uniform_states(p, 400, None, "cpu"))[0]
    near = margins(uniform_states(p, 400, None, "cpu", value=w, pool=8))[0]
    distance = lambda s: (s[..., 0].abs() - 0.5).abs()  # noqa: E731
    width = float(p.sample_high[0] - p.sample_low[0])
    assert distance(near).max() <= width / 8  # about 1/8 of the box is this close
    assert distance(plain).max() > width / 4
    assert (near[..., 0].abs() < 0.5).any() and (near[..., 0].abs() > 0.5).any()  # both sides
    low, high = p.sample_low, p.sample_high
    assert ((near >= low) & (near <= high)).all()


@pytest.mark.parametrize("critic", ["q", "value"])
def test_critic_loss_fits_the_bellman_target(critic):
    torch.manual_seed(0)
    p = get_problem("double_integrator")
    nets = StageNetworks(p, {"critic": critic, **NET})
    loss = MaxMinDDPGLoss(nets.control, nets.disturbance, nets.critic, TargetRule("H"), p, critic, 0.95)
    x = p.sample(256, generator=torch.Generator().manual_seed(1))
    td = batch(p, x, u=p.sample_low.new_ones(256, 1), d=-p.sample_low.new_ones(256, 1))
    with torch.no_grad():
        a, r = loss.rule(*margins(td))
        target = bellman_target(a, r, next_value(p, nets, td), 0.95, loss.rule.undiscounted)
        torch.testing.assert_close(loss.targets(td)[..., -1], target)  # target nets fixed from here
    opt = torch.optim.Adam(nets.critic.parameters(), lr=3e-3)
    first = None
    for _ in range(300):
        lc, _ = loss.loss_value(td)
        first = first if first is not None else lc.item()
        opt.zero_grad()
        lc.backward()
        opt.step()
    with torch.no_grad():
        final = (loss.values(td)[..., -1] - target[:, None]).pow(2).mean().item()  # [B, members]
    assert final < 0.05 * first


@pytest.mark.parametrize("critic", ["q", "value"])
def test_actor_loss_makes_control_ascend_and_disturbance_descend(critic):
    torch.manual_seed(0)
    p = get_problem("harvester")
    nets = StageNetworks(p, {"critic": critic, **NET})
    nn.init.normal_(nets.critic.module.net[-1].weight)  # critics start constant: give this one a slope
    loss = MaxMinDDPGLoss(nets.control, nets.disturbance, nets.critic, TargetRule("H"), p, critic, 0.95)
    x = p.sample(512, generator=torch.Generator().manual_seed(2))
    td = batch(p, x)
    value = lambda u, d: loss._critic_heads(x, u, d).mean().item()  # noqa: E731
    with torch.no_grad():
        u0, d0 = nets.control_policy(x), nets.disturbance_policy(x)
        before_u, before_d = value(u0, d0), value(u0, d0)
    params = [*nets.control.parameters(), *nets.disturbance.parameters()]
    critic_before = [q.clone() for q in nets.critic.parameters()]
    opt = torch.optim.Adam(params, lr=1e-2)
    for _ in range(50):
        la = loss.loss_actor(td)
        opt.zero_grad()
        la.backward()
        opt.step()
    with torch.no_grad():
        u1, d1 = nets.control_policy(x), nets.disturbance_policy(x)
        assert value(u1, d0) > before_u  # the control alone raises the critic
        assert value(u0, d1) < before_d  # the disturbance alone lowers it
    for q0, q1 in zip(critic_before, nets.critic.parameters()):
        assert torch.equal(q0, q1) and q1.grad is None  # actor losses never touch the critic


def test_reverse_gradient():
    x = torch.tensor([1.0, -2.0], requires_grad=True)
    y = reverse_gradient(x)
    (y * torch.tensor([3.0, 4.0])).sum().backward()
    torch.testing.assert_close(y.detach(), x.detach())
    torch.testing.assert_close(x.grad, torch.tensor([-3.0, -4.0]))


def test_switching_policy_uses_pi_h_exactly_where_hg_positive():
    p = get_problem("double_integrator")
    h_nets = StageNetworks(p, {"critic": "value", **NET})
    v_nets = StageNetworks(p, {"critic": "value", **NET})
    with torch.no_grad():  # H = 0 for x2 < 0 (in the kernel where also g > 0), -1 elsewhere
        h_nets.critic.module.net = Const(lambda z: torch.where(z[..., 1] < 0, 0.0, -1.0))
    h_nets.control.module.net = Const(lambda z: torch.full(z.shape[:-1], 5.0))  # tanh(5): ~ +u_max
    v_nets.control.module.net = Const(lambda z: torch.full(z.shape[:-1], -5.0))
    pi = SwitchingPolicy(p, h_nets, v_nets, hg_threshold=0.01)
    x = torch.tensor([[0.5, -1.0], [0.5, 1.0], [2.0, -1.0], [-0.9, -4.0]])
    hg = pi.hg(x)
    torch.testing.assert_close(hg, torch.tensor([0.5, -1.0, -1.0, 0.1]), atol=1e-6, rtol=0)
    u = pi(x)[:, 0]
    assert (u[hg > 0] > 2.9).all() and (u[hg <= 0] < -2.9).all()


def test_sampled_worst_case_picks_the_minimising_candidate():
    p = get_problem("vtol")  # 2-D disturbance box: 4 vertices
    torch.testing.assert_close(disturbance_vertices(p).abs(), torch.full((4, 2), 0.3))
    assert len({tuple(v.tolist()) for v in disturbance_vertices(p)}) == 4
    x = p.sample(64, generator=torch.Generator().manual_seed(0))
    control = lambda x: torch.zeros(*x.shape[:-1], 3)  # noqa: E731
    learned = lambda x: torch.zeros(*x.shape[:-1], 2)  # noqa: E731
    # value = y-velocity of the next state plus a state-dependent pull on the x-velocity
    weight = torch.linspace(-1, 1, 64)
    value = lambda x, xn: xn[..., 4] + weight * xn[..., 3]  # noqa: E731
    d = sampled_worst_case(p, control, value, [learned], torch.Generator().manual_seed(1), n_random=8)(x)
    assert d.shape == (64, 2)
    # the minimiser over the box is a vertex: wind -0.3 in y, and in x against the sign of weight
    torch.testing.assert_close(d[:, 1], torch.full((64,), -0.3))
    torch.testing.assert_close(d[:, 0], torch.where(weight > 0, -0.3, 0.3))
    # and no candidate, learned or vertex, does worse than the chosen one
    chosen = value(x, p.step(x, control(x), d))
    for cand in (learned(x), *(v.expand(64, 2) for v in disturbance_vertices(p))):
        assert (chosen <= value(x, p.step(x, control(x), cand)) + 1e-6).all()


def test_checkpoint_roundtrip_and_errors(tmp_path):
    p = get_problem("harvester")
    payload = {"stage": "H", "problem": p.describe(), "weights": {"w": torch.ones(3)}}
    path = tmp_path / "checkpoints" / "H_last.pt"
    save_checkpoint(path, payload)
    assert not list(path.parent.glob(".*"))  # no temporary file left behind
    assert load_checkpoint(path, "harvester", "H")["weights"]["w"].sum() == 3
    with pytest.raises(CheckpointError, match="not 'vtol'"):
        load_checkpoint(path, "vtol")
    with pytest.raises(CheckpointError, match="expected stage V"):
        load_checkpoint(path, "harvester", "V")
    # a problem, not just its name: its constants must be the trained ones
    assert load_checkpoint(path, get_problem("harvester"), "H")["stage"] == "H"
    with pytest.raises(CheckpointError, match=re.escape("with d_max=1.0 (configured: 0.5)")):
        load_checkpoint(path, get_problem("harvester", d_max=0.5), "H")
    with pytest.raises(CheckpointError, match="not found"):
        load_checkpoint(tmp_path / "nope.pt")
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="cannot read"):
        load_checkpoint(bad)


def test_critic_ensemble_value_is_its_lowest_member():
    torch.manual_seed(0)
    p = get_problem("vtol")
    for critic in ("value", "q"):
        nets = StageNetworks(p, {"critic": critic, **NET, "ensemble": 2})
        for layer in [m for m in nets.critic.module.net if hasattr(m, "weight")]:
            nn.init.normal_(layer.weight)  # critics start constant: give the members distinct slopes
        x = p.sample(64, generator=torch.Generator().manual_seed(0))
        args = (x,) if critic == "value" else (x, nets.control_policy(x), nets.disturbance_policy(x))
        members = nets.critic.module(*args)
        assert members.shape == (64, 2) and not torch.allclose(members[:, 0], members[:, 1])
        torch.testing.assert_close(nets.value()(x), members.min(-1, keepdim=True).values)
        loss = MaxMinDDPGLoss(nets.control, nets.disturbance, nets.critic, TargetRule("H"), p, critic)
        td = batch(p, x)  # agent dim 1
        assert loss.values(td).shape == (64, 1, 2, 1) and loss.targets(td).shape == (64, 1, 1)
        with torch.no_grad():  # the target bootstraps from the lowest member
            a, r = loss.rule(*margins(td))
            expected = bellman_target(a, r, next_value(p, nets, td), 0.95, loss.rule.undiscounted)
            torch.testing.assert_close(loss.targets(td)[..., -1], expected)


@pytest.mark.parametrize("critic", ["q", "value"])
def test_asinh_critic_keeps_the_sign_and_regresses_in_asinh_space(critic, tmp_path):
    """``network.asinh_scale = c``: the set's head outputs ``W = c sinh(w)`` and starts at its
    initial value; its loss is the distance between ``asinh(W / c)`` and ``asinh(y / c)``, plus the
    plain head's own regression; the actors ascend the plain head."""
    torch.manual_seed(0)
    p = get_problem("double_integrator")
    c = 0.01
    nets = StageNetworks(p, {"critic": critic, **NET, "asinh_scale": c}, init_value=-0.2)
    x = p.sample(256, generator=torch.Generator().manual_seed(3))
    torch.testing.assert_close(nets.value()(x), torch.full((256, 1), -0.2))
    out = nets.critic.module.output
    w = torch.linspace(-8, 8, 101)
    torch.testing.assert_close(out.inverse(out(w)), w)
    assert torch.equal(out(w) > 0, w > 0)
    near_0, near_1 = torch.tensor([1e-3, 1e-2]), torch.tensor([1.0, 1.009])  # the same gap in W
    gap = lambda v: (out.inverse(v)[1] - out.inverse(v)[0]).item()  # noqa: E731
    assert gap(near_0) > 50 * gap(near_1)  # near 0 it is resolved far more finely
    for layer in [m for m in nets.critic.module.net if hasattr(m, "weight")]:
        nn.init.normal_(layer.weight, std=0.3)
    loss = MaxMinDDPGLoss(nets.control, nets.disturbance, nets.critic, TargetRule("RA"), p, critic, 0.95)
    td = batch(p, x, x_next=p.step(x, torch.zeros(256, 1), torch.zeros(256, 1)))
    value, info = loss.loss_value(td)
    with torch.no_grad():
        values, targets = loss.values(td), loss.targets(td)[:, :, None]  # heads: (actors', set's)
        assert values.shape == (256, 1, 1, 2) and targets.shape == (256, 1, 1, 2)
        set_loss = (torch.asinh(values[..., -1] / c) - torch.asinh(targets[..., -1] / c)).pow(2)
        policy_loss = (values[..., 0] - targets[..., 0]).pow(2)
        torch.testing.assert_close(value, (set_loss + policy_loss).mean())
        assert not torch.allclose(values[..., 0], values[..., -1])  # two heads
        # the actors ascend the plain head, not the set's
        x_ = td["control", "observation"]
        u, d = nets.control_policy(x_), nets.disturbance_policy(x_)
        args = (p.step(x_, u, d),) if critic == "value" else (x_, u, d)
        torch.testing.assert_close(loss.loss_actor(td), -nets.critic.module.heads(*args)[..., 0].mean())
    # the config travels with the checkpoint; an older one without the key loads as c = 0
    assert StageNetworks.normalise({"critic": critic, **NET})["asinh_scale"] == 0.0
    again = StageNetworks.from_checkpoint(p, {"network_config": nets.config, "networks": nets.state_dict()})
    torch.testing.assert_close(again.value()(x), nets.value()(x))


def test_critic_loss_is_the_mean_squared_td_error():
    torch.manual_seed(0)
    p = get_problem("harvester")
    nets = StageNetworks(p, {"critic": "value", **NET})
    nn.init.normal_(nets.critic.module.net[-1].weight)
    td = batch(p, p.sample(256, generator=torch.Generator().manual_seed(3)))
    plain = MaxMinDDPGLoss(nets.control, nets.disturbance, nets.critic, TargetRule("H"), p, "value")
    with torch.no_grad():
        a, r = plain.rule(*margins(td))
        delta = plain.values(td)[..., -1].squeeze(-1) - bellman_target(
            a, r, next_value(p, nets, td), 0.95, "positive"
        )
        torch.testing.assert_close(plain.loss_value(td)[0], delta.pow(2).mean())


def test_loss_keys_plug_in_another_layout_and_write_the_td_error():
    torch.manual_seed(0)
    p = get_problem("double_integrator")
    nets = StageNetworks(p, {"critic": "q", **NET})
    nn.init.normal_(nets.critic.module.net[-1].weight)
    loss = MaxMinDDPGLoss(nets.control, nets.disturbance, nets.critic, TargetRule("RA"), p, "q")
    assert ("control", "info", "target_margin") in loss.in_keys and (
        "next",
        "control",
        "observation",
    ) in loss.in_keys
    td = batch(p, p.sample(128, generator=torch.Generator().manual_seed(4)))
    expected = loss.loss_value(td)[0]
    assert td["td_error"].shape == (128,) and (td["td_error"] >= 0).all() and td["td_error"].max() > 0
    other = TensorDict(
        {
            "agents": {"obs": td["control", "observation"], "u": td["control", "action"]},
            "adversary": {"d": td["disturbance", "action"]},
            "g": td["control", "info", "target_margin"],
            "l": td["control", "info", "safety_margin"],
            "next": {"agents": {"obs": td["next", "control", "observation"]}},
        },
        [128],
    )
    loss.set_keys(
        observation=("agents", "obs"),
        control_action=("agents", "u"),
        disturbance_action=("adversary", "d"),
        target_margin="g",
        safety_margin="l",
        priority="prio",
    )
    assert ("next", "agents", "obs") in loss.in_keys
    torch.testing.assert_close(loss.loss_value(other)[0], expected)
    torch.testing.assert_close(other["prio"], td["td_error"])
    with pytest.raises(ValueError, match="not an accepted tensordict key"):
        loss.set_keys(reward="r")


def test_disturbance_corners_give_the_targets_min_over_the_corners_with_the_actors_control():
    """``disturbance_corners`` alone: the targets' ``min_d`` also ranges over the disturbance box's
    corners, the control stays the actor's, so a target can only fall."""
    torch.manual_seed(0)
    p = get_problem("double_integrator")
    nets = StageNetworks(p, {"critic": "value", **NET})
    nn.init.normal_(nets.critic.module.net[-1].weight)  # critics start constant: give this one a slope
    make = lambda n: MaxMinDDPGLoss(  # noqa: E731
        nets.control, nets.disturbance, nets.critic, TargetRule("H"), p, "value", 0.95, disturbance_corners=n
    )
    x = p.sample(256, generator=torch.Generator().manual_seed(3))
    with torch.no_grad():
        u = nets.control.module(x)
        _, cd = candidates(p, nets, x)
        worst = torch.stack([nets.value()(p.step(x, u, d))[:, 0] for d in cd]).amin(0)
        robust, plain = (make(n)._next_values(batch(p, x))[:, 0, -1] for n in (4, 0))
        torch.testing.assert_close(robust, worst)
        assert (robust <= plain).all() and (robust < plain - 1e-3).any()
    assert len(make(1).disturbance_corners) == 0  # a box with more corners than allowed adds none


def test_with_disturbance_corners_the_control_actor_ascends_the_targets_min_over_them():
    """The control actor ascends ``min_d W(f(x, pi_u, d))`` over the disturbance actor's action
    and the box's corners (what the targets back up); the disturbance actor still descends ``W``
    at the control actor's action."""
    torch.manual_seed(0)
    p = get_problem("double_integrator")
    nets = StageNetworks(p, {"critic": "value", **NET})
    nn.init.normal_(nets.critic.module.net[-1].weight)
    loss = MaxMinDDPGLoss(
        nets.control, nets.disturbance, nets.critic, TargetRule("H"), p, "value", 0.95, disturbance_corners=4
    )
    x = p.sample(256, generator=torch.Generator().manual_seed(3))

    def grads(objective):
        nets.zero_grad()
        objective().backward()
        return [q.grad.clone() for q in (*nets.control.parameters(), *nets.disturbance.parameters())]

    def expected():
        u, d = nets.control.module(x), nets.disturbance.module(x)
        value = lambda nxt: nets.critic.module.heads(nxt)[..., 0, 0]  # noqa: E731
        ds = [d.detach(), *(c.expand_as(d) for c in disturbance_vertices(p))]
        worst = torch.stack([value(p.step(x, u, di)) for di in ds])
        return -worst.amin(0).mean() + value(p.step(x, u.detach(), d)).mean()

    got, want = grads(lambda: loss.loss_actor(batch(p, x))), grads(expected)
    for g, w in zip(got, want):
        torch.testing.assert_close(g, w)
    plain = MaxMinDDPGLoss(nets.control, nets.disturbance, nets.critic, TargetRule("H"), p, "value", 0.95)
    assert any(not torch.allclose(g, w) for g, w in zip(grads(lambda: plain.loss_actor(batch(p, x))), got))


@pytest.mark.parametrize("stage, corners", [("H", 0), ("RA", 0), ("RA", 2)])
def test_a_k_step_target_is_one_backup_of_the_k_minus_1_step_target_one_step_on(stage, corners):
    """``target_steps = k``: the target at ``x`` backs up, once, the ``(k-1)``-step target at the
    next state of the target actors' path, ``x_1 = f(x, pi_u'(x), pi_d'(x))``; so at a state the
    actors keep still, a value is ``gamma^k`` times itself. With disturbance corners the path's
    disturbance is the candidate with the lowest ``W'(f(x, pi_u'(x), d))``."""
    torch.manual_seed(0)
    p = get_problem("double_integrator")
    nets = StageNetworks(p, {"critic": "value", **NET})
    nn.init.normal_(nets.critic.module.net[-1].weight)
    rule = TargetRule(stage)
    make = lambda k: MaxMinDDPGLoss(  # noqa: E731
        nets.control,
        nets.disturbance,
        nets.critic,
        rule,
        p,
        "value",
        0.9,
        target_steps=k,
        disturbance_corners=corners,
    )
    x = p.sample(256, generator=torch.Generator().manual_seed(3))
    with torch.no_grad():
        u, (_, cd) = nets.control.module(x), candidates(p, nets, x)
        cd = cd[: 1 + (corners > 0) * len(disturbance_vertices(p))]
        nxt = torch.stack([p.step(x, u, d) for d in cd])
        worst = nets.value()(nxt)[..., 0].argmin(0)
        x1 = nxt[worst, torch.arange(len(x))]
        assert not corners or (worst > 0).any()  # a corner is worse than the actor somewhere
        avoid, reach = rule(x, p.target_margin(x), p.safety_margin(x))
        for k in (2, 3):
            one_on = make(k - 1).targets(batch(p, x1))[:, 0]
            expected = bellman_target(avoid[:, None], reach[:, None], one_on, 0.9, rule.undiscounted)
            torch.testing.assert_close(make(k).targets(batch(p, x))[:, 0], expected)
        assert not torch.allclose(make(2).targets(batch(p, x)), make(1).targets(batch(p, x)))


def test_run_dir_of_inverts_the_checkpoint_layout(tmp_path):
    """A report finds the learning curves of evaluated checkpoints in their run directories."""
    assert run_dir_of(stage_checkpoint_path(tmp_path / "run", "V", "best")) == tmp_path / "run"
    assert run_dir_of(tmp_path / "elsewhere" / "V.pt") is None


def candidates(p, nets, x):
    """The candidate actions of ``nets`` at ``x`` (the actors' first, then the boxes' corners)."""
    b = len(x)
    cu = torch.cat(
        (
            nets.control.module(x)[None],
            box_corners(p.control_low, p.control_high, 4)[:, None].expand(-1, b, -1),
        )
    )
    cd = torch.cat((nets.disturbance_policy(x)[None], disturbance_vertices(p)[:, None].expand(-1, b, -1)))
    return cu, cd


def test_corner_candidates_give_the_targets_max_min_and_the_policy_its_winner():
    torch.manual_seed(0)
    p = get_problem("harvester")  # 2-D control and disturbance boxes: 4 corners each
    nets = StageNetworks(p, {"critic": "value", **NET, "corners": 4})
    nn.init.normal_(nets.critic.module.net[-1].weight)  # critics start constant: give this one a slope
    loss = MaxMinDDPGLoss(
        nets.control, nets.disturbance, nets.critic, TargetRule("H"), p, "value", 0.95, corners=4
    )
    # 128 states x 15 candidate pairs: more rows than one critic call takes (networks.CHUNK)
    x = p.sample(128, generator=torch.Generator().manual_seed(3))
    with torch.no_grad():
        cu, cd = candidates(p, nets, x)
        assert len(cu) * len(cd) * len(x) > CHUNK
        w = torch.stack([torch.stack([nets.value()(p.step(x, u, d))[:, 0] for d in cd]) for u in cu])
        robust = w.amin(1)  # [Cu, B]: each control against its worst candidate disturbance
        # the targets' next value (target networks = online ones, as built): max_u min_d
        torch.testing.assert_close(loss._next_values(batch(p, x))[:, 0, -1], robust.amax(0))
        # the policy plays the winner, and the corners beat the actor somewhere
        torch.testing.assert_close(nets.control_policy(x), cu[robust.argmax(0), torch.arange(128)])
        assert (robust.argmax(0) > 0).any()
    # a box with more corners than allowed adds none: the actors alone
    assert box_corners(p.control_low, p.control_high, 3).shape == (0, 2)
    plain = StageNetworks(p, {"critic": "value", **NET, "corners": 3})
    plain.load_state_dict(nets.state_dict())
    with torch.no_grad():
        torch.testing.assert_close(plain.control_policy(x), nets.control.module(x))


@pytest.mark.parametrize("bound", [None, 4.0])
def test_a_saturated_actor_recovers_only_with_the_saturation_bound(bound):
    """A control actor whose pre-activation is far past the box's edge has no gradient (tanh'(20)
    is 1e-17): without ``algo.optim.saturation_bound`` it stays at that corner whatever the critic
    says; with it, the penalty pulls the pre-activation back to where the critic's slope moves it."""
    torch.manual_seed(0)
    p = get_problem("double_integrator")
    nets = StageNetworks(p, {"critic": "value", **NET})
    nn.init.normal_(nets.critic.module.net[-1].weight)  # a critic with a slope
    actor = nets.control.module
    nn.init.zeros_(actor.net[-1].weight)
    nn.init.constant_(actor.net[-1].bias, 20.0)  # every state at the upper corner, saturated
    loss = MaxMinDDPGLoss(
        nets.control, nets.disturbance, nets.critic, TargetRule("H"), p, "value", 0.95, saturation_bound=bound
    )
    x = p.sample(512, generator=torch.Generator().manual_seed(2))
    td = batch(p, x)
    with torch.no_grad():
        u0 = nets.control_policy(x)
    opt = torch.optim.Adam(nets.control.parameters(), lr=1e-2)
    for _ in range(300):
        opt.zero_grad()
        loss.loss_actor(td).backward()
        opt.step()
    with torch.no_grad():
        u1 = nets.control_policy(x)
        moved = (u1 - u0).abs().max().item()
        if bound is None:
            assert moved < 1e-6  # stuck at the corner
        else:
            assert actor.preactivation(x).abs().max() < bound + 1.0
            assert moved > 0.02 * float(p.control_high[0])  # off the corner: the gradient lives again


def test_the_saturation_bound_leaves_a_frozen_control_alone():
    """The best response trains a disturbance against a frozen control (no tanh actor): with the
    bound on, only the disturbance actor's pre-activation is penalised, and the loss runs."""
    from tensordict.nn import TensorDictModule

    from ras_torchrl.verification.best_response import FrozenControl

    p = get_problem("double_integrator")
    nets = StageNetworks(p, {"critic": "value", **NET})
    keys = (nets.control.in_keys, nets.control.out_keys)
    frozen = TensorDictModule(FrozenControl(nets.control_policy), *keys)
    args = (frozen, nets.disturbance, nets.critic, TargetRule("H"), p, "value")
    loss = MaxMinDDPGLoss(*args, saturation_bound=4.0)
    nn.init.constant_(nets.disturbance.module.net[-1].bias, 10.0)  # 6 past the bound: penalised
    x = p.sample(64, generator=torch.Generator().manual_seed(0))
    free = MaxMinDDPGLoss(*args)
    assert loss.loss_actor(batch(p, x)) > free.loss_actor(batch(p, x)) + 30


def test_target_networks_play_their_own_parameters_and_give_the_online_ones_back():
    """``_target`` puts a network's target parameters in for a block, as ``to_module`` does: after a
    change of the target parameters, after ``load_state_dict`` and after moving the loss
    (``double``), the target actors and critic compute with them, and the online ones are back after."""
    torch.manual_seed(0)
    p = get_problem("double_integrator")
    nets = StageNetworks(p, {"critic": "value", **NET})
    loss = MaxMinDDPGLoss(nets.control, nets.disturbance, nets.critic, TargetRule("H"), p, "value")
    x = p.sample(64, generator=torch.Generator().manual_seed(1))

    def check(x):
        for which in ("control", "disturbance"):
            params, module = getattr(loss, f"target_{which}_actor_params"), getattr(loss, f"{which}_actor")
            with params.to_module(module):
                expected = module.module(x)
            online = module.module(x)
            assert not torch.allclose(expected, online)
            torch.testing.assert_close(loss._act(x, which, target=True), expected, rtol=0, atol=0)
            torch.testing.assert_close(module.module(x), online, rtol=0, atol=0)
        with loss.target_critic_params.to_module(loss.critic):
            expected = loss.critic.module.heads(x)
        assert not torch.allclose(expected, loss.critic.module.heads(x))
        torch.testing.assert_close(loss._critic_heads(x, None, None, target=True), expected, rtol=0, atol=0)

    with torch.no_grad():
        for name in ("control_actor", "disturbance_actor", "critic"):
            getattr(loss, f"target_{name}_params").apply_(
                lambda t: t.add_(0.1 * torch.randn_like(t)) if t.is_floating_point() else t
            )
        loss._act(x, "control", target=True)  # the slots are found
        check(x)
        state = {k: v + 0.05 if v.is_floating_point() else v for k, v in loss.state_dict().items()}
        loss.load_state_dict(state)
        check(x)
        loss.double()
        check(x.double())


@pytest.mark.parametrize("stage", ["H", "V", "RA"])
def test_a_value_floor_raises_the_deep_targets_and_keeps_every_sign(stage):
    """``value_floor``: the targets are at least the floor, equal above it, and of the same sign
    everywhere (the sets depend on the signs alone); the floor is ``-f`` times the stage's largest
    positive value, and the critic starts no lower."""
    from omegaconf import OmegaConf

    from ras_torchrl.learner import make_networks, value_floor

    torch.manual_seed(0)
    p = get_problem("double_integrator")
    h = Const(lambda x: x[..., 0].abs() - 0.5) if stage == "V" else None
    rule = TargetRule(stage, h)
    stages = {stage: {"value_floor": 0.5, "network": {"ensemble": None}}}
    cfg = OmegaConf.create({"critic": "value", "network": NET, "stages": stages})
    floor = value_floor(p, cfg, stage, rule)
    assert floor == -0.5 * rule.largest_value(p) < 0
    nets = StageNetworks(p, {"critic": "value", **NET})
    nn.init.normal_(nets.critic.module.net[-1].weight)
    make = lambda f: MaxMinDDPGLoss(  # noqa: E731
        nets.control, nets.disturbance, nets.critic, rule, p, "value", 0.9, target_steps=2, value_floor=f
    )
    td = batch(p, p.sample(512, generator=torch.Generator().manual_seed(4)))
    with torch.no_grad():
        free, floored = make(None).targets(td), make(floor).targets(td)
    assert (free < floor).any() and (floored >= floor).all()
    torch.testing.assert_close(floored[free >= floor], free[free >= floor])
    assert torch.equal(floored > 0, free > 0) and torch.equal(floored < 0, free < 0)
    assert (
        float(make_networks(p, cfg, stage, rule).value()(td["control", "observation"][:, 0]).min())
        >= floor - 1e-5
    )
