"""Dynamics and margins of the three problems against hand computations from PROBLEMS.md."""

import math

import pytest
import torch

import envs
from envs import get_problem, wrap_angle

NAMES = ["double_integrator", "harvester", "vtol"]


def t(*v, dtype=torch.float64):
    return torch.tensor(v, dtype=dtype)


# ----------------------------------------------------------------- double integrator
def test_double_integrator_step_uses_dt_squared():
    p = get_problem("double_integrator")
    x = p.step(t(1.0, 2.0), t(1.5), t(-0.5))
    # x1' = 1 + 0.1*2 + 0.01*(1.0) ; x2' = 2 + 0.1*1.0
    torch.testing.assert_close(x, t(1.0 + 0.2 + 0.01, 2.1))


def test_double_integrator_clips_actions():
    p = get_problem("double_integrator")
    torch.testing.assert_close(p.step(t(0.0, 0.0), t(10.0), t(-10.0)), p.step(t(0.0, 0.0), t(3.0), t(-2.0)))
    torch.testing.assert_close(p.step(t(0.0, 0.0), t(10.0), t(0.0)), t(0.03, 0.3))


def test_double_integrator_margins():
    p = get_problem("double_integrator")
    g = p.target_margin(t(0.25, 4.0))
    assert g.item() == pytest.approx(0.75)
    assert p.target_margin(t(-1.5, 0.0)).item() == pytest.approx(-0.5)
    assert p.safety_margin(t(3.2, 0.0)).item() == pytest.approx(-0.8)  # inside the obstacle at +3
    assert p.safety_margin(t(-3.0, 0.0)).item() == pytest.approx(2.0)  # -3 is free (formula, not text)
    assert p.safety_margin(t(0.0, 4.9)).item() == pytest.approx(0.1)  # domain box in velocity
    assert p.safety_margin(t(-5.5, 0.0)).item() == pytest.approx(-0.5)  # left the domain


# ----------------------------------------------------------------- harvester
def test_harvester_step_by_hand():
    p = get_problem("harvester")
    x = t(1.0, -2.0, 0.3, 2.0, 0.5)
    u = t(1.0, -2.0)
    d = t(0.7)
    y = p.step(x, u, d)
    expected = t(
        1.0 + 0.1 * (math.cos(0.3) * 2.0 - 0.5 - 1.0),
        -2.0 + 0.1 * math.sin(0.3) * 2.0,
        0.3 + 0.1,
        2.0 - 0.2,
        0.5 + 0.07,
    )
    torch.testing.assert_close(y, expected)


def test_harvester_saturations_and_wrap():
    p = get_problem("harvester")
    y = p.step(t(0.0, -2.0, math.pi - 0.05, 2.95, 0.98), t(1.5, 3.0), t(1.0))
    assert y[2].item() == pytest.approx(-math.pi + 0.1, abs=1e-9)  # wrapped to [-pi, pi)
    assert y[3].item() == pytest.approx(3.0)  # speed saturates at 3
    assert y[4].item() == pytest.approx(1.0)  # x5 saturates at 1
    y = p.step(t(0.0, -2.0, 0.0, -2.95, 0.02), t(0.0, -3.0), t(-1.0))
    assert y[3].item() == pytest.approx(-3.0)
    assert y[4].item() == pytest.approx(0.0)
    # explicit Euler: x1' uses the old speed, not the updated one
    y = p.step(t(0.0, -2.0, 0.0, 1.0, 0.0), t(0.0, 3.0), t(0.0))
    assert y[0].item() == pytest.approx(0.1 * (1.0 - 0.0 - 1.0))


def test_wrap_angle_range():
    a = torch.linspace(-20, 20, 1001, dtype=torch.float64)
    w = wrap_angle(a)
    assert (w >= -math.pi).all() and (w < math.pi).all()
    torch.testing.assert_close(torch.sin(w), torch.sin(a))
    assert wrap_angle(t(math.pi)).item() == pytest.approx(-math.pi)


def test_harvester_margins():
    p = get_problem("harvester")
    centre = t(0.0, -2.0, 0.0, 0.0, 0.0)
    assert p.target_margin(centre).item() == pytest.approx(1.5)
    assert p.target_margin(t(0.0, 0.0, 0, 0, 0)).item() == pytest.approx(-0.5)
    assert p.safety_margin(centre).item() == pytest.approx(min(2.0 + 0.4, 2.0 - 0.8, 2.0 - 0.8, 6.0, 6.0))
    assert p.safety_margin(t(0.0, 0.6, 0, 0, 0)).item() < 0  # unharvested field above x2 = 0.4
    assert p.safety_margin(t(10.0, -0.5, 0, 0, 0)).item() < 0  # crops in front of the harvester
    assert p.safety_margin(t(-3.0, -0.5, 0, 0, 0)).item() > 0  # harvested strip behind it
    assert p.safety_margin(t(0.3, -0.3, 0, 0, 0)).item() < 0  # the harvester itself
    assert p.safety_margin(t(-6.5, -3.0, 0, 0, 0)).item() == pytest.approx(-0.5)  # domain in x1
    assert p.safety_margin(t(0.0, -8.5, 0, 0, 0)).item() == pytest.approx(-0.5)  # domain in x2


# ----------------------------------------------------------------- vtol
def test_vtol_step_by_hand():
    p = get_problem("vtol")
    pe, ve = [0.5, -0.2, 0.1], [1.0, 1.95, -0.5]
    p1, v1 = [2.0, 2.0, 0.5], [0.1, -0.2, 0.0]
    p2, v2 = [-2.0, 0.0, -0.5], [0.0, 0.3, 0.2]
    x = t(*pe, *ve, *p1, *v1, *p2, *v2)
    u, d = t(0.5, 1.0, -1.0), t(0.2, -0.3)
    y = p.step(x, u, d)
    acc = [0.5 + 0.2, 1.0 - 0.3, -1.0]
    ve_n = [max(-2.0, min(2.0, v + 0.1 * a)) for v, a in zip(ve, acc)]
    exp = [a + 0.1 * b for a, b in zip(pe, ve)] + ve_n
    for p_i, v_i, pbar in ((p1, v1, (1.5, 1.5, 0.0)), (p2, v2, (-1.5, 1.0, 0.0))):
        a_i = [max(-0.5, min(0.5, 1.0 * (b - q) - 2.0 * v)) for q, v, b in zip(p_i, v_i, pbar)]
        exp += [q + 0.1 * v for q, v in zip(p_i, v_i)] + [v + 0.1 * a for v, a in zip(v_i, a_i)]
    torch.testing.assert_close(y, t(*exp))
    assert y[4].item() == pytest.approx(2.0)  # ego speed saturates


def test_vtol_margins():
    p = get_problem("vtol")
    far1, far2 = [2.5, 2.5, 0.0, 0, 0, 0], [-2.5, -2.5, 0.0, 0, 0, 0]
    x = t(0.1, 0.0, 0.0, 0, 0, 0, *far1, *far2)
    assert p.target_margin(x).item() == pytest.approx(0.4)
    x = t(1.5, 0.3, 0.0, 0, 0, 0, *far1, *far2)  # 0.3 from the building axis: r_b + r_d = 0.45
    assert p.safety_margin(x).item() == pytest.approx(-0.15)
    x = t(2.5, 2.3, 0.0, 0, 0, 0, *far1, *far2)  # 0.2 from VTOL 1: 2 r_d = 0.3
    assert p.safety_margin(x).item() == pytest.approx(-0.1)
    x = t(0.0, -1.0, 0.95, 0, 0, 0, *far1, *far2)  # near the ceiling of the domain
    assert p.safety_margin(x).item() == pytest.approx(0.05)


# ----------------------------------------------------------------- generic
@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_batched_shapes_dtypes_and_broadcast(name, dtype):
    p = get_problem(name)
    gen = torch.Generator().manual_seed(0)
    x = p.sample(12, generator=gen, dtype=dtype).reshape(3, 4, p.state_dim)
    u = torch.zeros(3, 4, p.control_dim, dtype=dtype)
    d = torch.zeros(1, 1, p.disturbance_dim, dtype=dtype)
    y = p.step(x, u, d)
    assert y.shape == x.shape and y.dtype == dtype
    assert p.target_margin(y).shape == (3, 4) and p.safety_margin(y).dtype == dtype
    # batched and one-at-a-time agree
    y0 = p.step(x[1, 2], u[1, 2], d[0, 0])
    torch.testing.assert_close(y[1, 2], y0)
    torch.testing.assert_close(p.gbar(x), torch.minimum(p.target_margin(x), p.safety_margin(x)))


@pytest.mark.parametrize("name", NAMES)
def test_sample_inside_box_and_seeded(name):
    p = get_problem(name)
    a = p.sample(500, generator=torch.Generator().manual_seed(3))
    b = p.sample(500, generator=torch.Generator().manual_seed(3))
    assert torch.equal(a, b) and a.shape == (500, p.state_dim)
    assert (a >= p.sample_low).all() and (a <= p.sample_high).all()


def test_overrides_and_errors():
    p = get_problem("double_integrator", d_max=1.0, dt=0.05)
    assert p.disturbance_high.item() == 1.0 and p.dt == 0.05
    assert get_problem("vtol", pbar_1=[1.0, 1.0, 0.0]).pbar_1 == (1.0, 1.0, 0.0)
    # the built-in names, and any a user registered (other tests register theirs in this process)
    with pytest.raises(
        ValueError, match="unknown problem 'cartpole'; valid names: double_integrator, .*harvester, vtol"
    ):
        get_problem("cartpole")
    with pytest.raises(ValueError, match="valid constants"):
        get_problem("harvester", gravity=9.8)
    with pytest.raises(ValueError, match="positive"):
        get_problem("harvester", dt=0.0)
    with pytest.raises(ValueError, match="3 numbers"):
        get_problem("vtol", pbar_1=[1.0, 1.0])
    p = get_problem("harvester")
    with pytest.raises(ValueError, match=r"shape \(\.\.\., 5\)"):
        p.step(torch.zeros(4, 3), torch.zeros(4, 2), torch.zeros(4, 1))
    with pytest.raises(ValueError, match="control action"):
        p.step(torch.zeros(4, 5), torch.zeros(4, 3), torch.zeros(4, 1))
    with pytest.raises(ValueError, match="non-finite reset state"):
        p.check_finite(torch.tensor([0.0, float("nan")]), "reset state")
    assert set(envs.PROBLEMS) == set(NAMES)
