"""Exact bounds on the VTOL's stage-H kernel (ras_torchrl/verification/vtol_kernel.py)."""

import numpy as np
import pytest
import torch

import envs
from ras_torchrl.tabular import polygon
from ras_torchrl.verification import vtol_kernel as vk


@pytest.fixture(scope="module")
def problem():
    return envs.get_problem("vtol")


@pytest.fixture(scope="module")
def kernels(problem):
    return vk.EgoKernels.build(problem, grid_size=10)


def admissible_controls(game, poly, states):
    """Per state, the exact interval of ``u`` that keeps both wind extremes inside ``poly``
    (each half-plane is linear in ``u``): independent of the recursion's set algebra."""
    a, b = polygon.halfplanes(poly)
    lo, hi = np.full(len(states), game.u_low), np.full(len(states), game.u_high)
    for d in (game.d_low, game.d_high):
        base = states @ game.A.T + game.B * d  # successor at u = 0
        slack = b - base @ a.T  # need (a . B) u <= slack
        coef = a @ game.B
        with np.errstate(divide="ignore"):
            bound = slack / coef
        hi = np.minimum(hi, np.where(coef > 1e-15, bound, np.inf).min(1))
        lo = np.maximum(lo, np.where(coef < -1e-15, bound, -np.inf).max(1))
        lo = np.where(((np.abs(coef) <= 1e-15) & (slack < 0)).any(1), np.inf, lo)
    return lo, hi


@pytest.mark.parametrize("axis,half_width", [(0, 0.5), (0, 0.15), (2, 0.5), (2, 0.3)])
def test_axis_kernel_is_the_exact_fixed_point(problem, axis, half_width):
    game = vk.axis_game(problem, axis)
    family = vk.axis_kernels(problem, axis, [half_width])
    poly = family.polygons[0]
    rng = np.random.default_rng(axis)
    vmax = problem.ego_speed_max
    pts = rng.uniform([-half_width, -vmax], [half_width, vmax], size=(20000, 2))
    inside = polygon.contains(poly, pts, margin=1e-6)
    outside = ~polygon.contains(poly, pts, margin=-1e-6)
    assert inside.sum() > 1000 and outside.sum() > 1000
    # the chain-based membership is the polygon's
    ours = family.contains(0, pts[:, 0], pts[:, 1])
    assert not (ours & outside).any() and ours[inside].all()
    # every state inside can be held inside against both wind extremes; no state of K_0 outside can
    lo, hi = admissible_controls(game, poly, pts)
    assert (lo[inside] <= hi[inside] + 1e-12).all()
    assert (lo[outside] > hi[outside]).all()
    # the speed clip never acts from the kernel
    assert family.max_abs_speed() <= vk.braking_speed_bound(problem, axis, half_width) + 1e-9
    assert vk.clip_inactive_margin(problem, axis, half_width) > 0


def test_kernels_grow_with_the_half_width(kernels):
    for family in kernels.grid:
        for small, big in zip(family.polygons[:-1], family.polygons[1:]):
            assert polygon.area(small) - polygon.area(polygon.intersect(small, big)) < 1e-12


def test_inner_inside_outer_inside_target(problem, kernels):
    rng = np.random.default_rng(0)
    low, high = (np.asarray(b) for b in problem.sample_bounds)
    x = low + rng.random((20000, 18)) * (high - low)
    x[:, 0:3] = rng.uniform(-0.55, 0.55, size=(20000, 3))  # a cube around T
    b = vk.kernel_bounds(problem, x, kernels)
    g = problem.target_margin(torch.as_tensor(x)).numpy()
    assert 0 < b.inner.sum() < b.outer.sum() < (g > 0).sum()
    assert not (b.inner & ~b.outer).any()
    assert (g[b.outer] > 0).all() and (g[b.inner] > 0).all()
    # a box kernel's state stays in its box, and its box is in T
    assert (np.abs(x[b.inner, 0:3]) < b.half_widths[b.inner]).all()


def test_inner_states_stay_under_braking(problem, kernels):
    x = vk.sample_target_states(problem, 8000, seed=1)
    b = vk.kernel_bounds(problem, x, kernels)
    start = x[b.inner][:120]
    assert len(start) == 120
    rng = np.random.default_rng(0)
    winds = (
        lambda z: vk.outward_wind(problem, z),
        lambda z: problem.d_max * np.where(z[:, 3:5] >= 0, 1.0, -1.0),
        lambda z: problem.d_max * rng.choice([-1.0, 1.0], size=(len(z), 2)),
    )
    for wind in winds:
        z = start.copy()
        for _ in range(200):
            z = vk.step(problem, z, vk.braking_control(problem, z, gain=2.0), wind(z))
            zt = torch.as_tensor(z)
            assert (problem.target_margin(zt) > 0).all() and (problem.safety_margin(zt) > 0).all()


def test_collisions_inside_target(problem):
    clear = vk.static_clearances(problem)
    assert clear == pytest.approx({"building": 0.55, "domain_xy": 2.5, "domain_z": 0.5})
    reach = problem.target_radius + 2 * problem.vtol_radius
    assert vk.center_distance_bound(problem, 1) > reach  # VTOL 1 never comes near T
    assert vk.center_distance_bound(problem, 2) == pytest.approx(0.725)  # VTOL 2 nearly never
    # VTOL 2 at x = -1 flying at +0.5 m/s towards T brakes at 0.5 m/s^2 and overshoots to x = -0.725;
    # from y = 0 it drifts towards its way point's y = 1 meanwhile, from y = -0.4 it crosses y = 0
    x = np.zeros((2, 18))
    x[:, 12:18] = (-1.0, 0.0, 0.0, 0.5, 0.0, 0.0)
    x[1, 13] = -0.4
    x[:, 6:9] = (3.0, 3.0, 0.0)
    d = vk.other_vtols_min_distance(problem, x)
    assert d.tail_lower_bound > 2 * problem.vtol_radius
    assert 0.725 - problem.target_radius < d.min_distance[0, 1] < 2 * problem.vtol_radius
    assert d.min_distance[1, 1] < 0.24  # 0.066 inside the safety distance
    corner = vk.collision_corner(problem, 2, 0, reach)
    assert -1.1 < corner.p_from < corner.p_to == -1.0 and 0.4 < corner.v_from < corner.v_to == 0.5
    share = vk.collision_share(problem, n=5000)
    assert share[1]["share"] == 0.0 and 1e-5 < share[2]["share"] < 5e-5
