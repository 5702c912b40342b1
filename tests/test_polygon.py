"""The polygon oracle (exact discrete-time kernel and RAS set of the double integrator)."""

import numpy as np
import pytest

import envs
from ras_torchrl.tabular import polygon


def test_polygon_primitives():
    square = polygon.box(-1, 1, -1, 1)
    assert polygon.area(square) == pytest.approx(4.0)
    assert polygon.area(polygon.intersect(square, square + 1.0)) == pytest.approx(1.0)
    assert polygon.area(polygon.intersect(square, square + 3.0)) == 0.0
    s1, s2 = np.array([-0.5, 0.0]), np.array([0.5, 0.0])
    assert polygon.area(polygon.minkowski_segment(square, s1, s2)) == pytest.approx(6.0)
    assert polygon.area(polygon.erode_segment(square, s1, s2)) == pytest.approx(2.0)


def test_kernel_hand_checkable_cases():
    # no disturbance and u_max >= domain / dt: any state can stop dead in one step -> K_0 is invariant
    full = polygon.viability_kernel(envs.get_problem("double_integrator", d_max=0.0, u_max=60.0))
    assert full.area == pytest.approx(2.0 * 10.0)
    # the disturbance overpowers the control: nothing stays in the target
    assert polygon.viability_kernel(envs.get_problem("double_integrator", d_max=3.5)).area == 0.0


def test_kernel_approaches_continuous_time_area():
    errors = [
        abs(polygon.viability_kernel(envs.get_problem("double_integrator", dt=dt)).area - 16 / 3)
        for dt in (0.1, 0.05, 0.025)
    ]
    assert errors[0] > errors[1] > errors[2]
    assert errors[2] < 0.06


def test_ras_recursion_reasoning_holds():
    problem = envs.get_problem("double_integrator")
    kernel = polygon.viability_kernel(problem)
    assert kernel.converged and max(kernel.checks.values()) < 1e-9
    ras = polygon.reach_avoid_stay_set(problem, kernel.polygon)
    assert ras.converged
    assert all(v < 1e-9 for v in ras.checks.values()), ras.checks
    assert kernel.area < ras.area < 7 * 10
