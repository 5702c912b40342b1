"""Grid solver: Bellman fixed points, accuracy vs the polygon oracle, Claim 1, rollouts."""

import math

import pytest
import torch

import envs
from ras_torchrl.config import load_group
from ras_torchrl.rollout import ras_task_success, reached_target, rollout
from ras_torchrl.tabular import clbf, polygon, solve
from ras_torchrl.tabular.bellman import TargetRule, backup, make_game
from ras_torchrl.tabular.policies import GridSwitchingPolicy, value_at

CFG = load_group("conf/algo/tabular.yaml")


@pytest.fixture(scope="session")
def problem():
    return envs.get_problem("double_integrator")


@pytest.fixture(scope="session")
def small(problem):
    return solve(
        problem,
        resolution=151,
        control_points=CFG.control_points,
        disturbance_points=CFG.disturbance_points,
        tolerance=CFG.tolerance,
    )


@pytest.fixture(scope="session")
def default(problem):
    return solve(
        problem,
        resolution=CFG.resolution,
        control_points=CFG.control_points,
        disturbance_points=CFG.disturbance_points,
        tolerance=CFG.tolerance,
        with_ra=False,
    )


@pytest.fixture(scope="session")
def oracle(problem):
    kernel = polygon.viability_kernel(problem)
    return kernel, polygon.reach_avoid_stay_set(problem, kernel.polygon)


def test_bellman_fixed_points(problem, small):
    s = small
    game = make_game(problem, s.grid, s.controls, s.disturbances)
    nodes = s.grid.points()
    g, l = problem.target_margin(nodes), problem.safety_margin(nodes)
    rules = [
        (TargetRule("H", torch.minimum(g, l), problem.gbar, None, s.gamma, "positive", True), s.H_margin),
        (TargetRule("V", l, problem.safety_margin, s.H_g, s.gamma, None, False), s.V),
        (TargetRule("RA", l, problem.safety_margin, g, s.gamma, None, False), s.V_RA),
    ]
    for rule, values in rules:
        residual = (backup(game, rule, values, game.successor_cap(rule.cap_fn)) - values).abs().max()
        assert residual <= CFG.tolerance, rule.name
    assert s.H.max() <= 0 and (s.H[s.kernel] == 0).all() and (s.H[~s.kernel] <= 0).all()
    assert torch.equal(s.H_g > 0, s.kernel)
    assert (s.V <= l).all() and (s.V >= torch.minimum(l, s.H_g)).all()
    assert (s.kernel <= s.ras_set).all() and (s.kernel <= (g > 0)).all()


def test_reach_scale_leaves_the_sets_and_scales_the_values_above_0(problem, small):
    """``{V > 0}`` and ``{V_RA > 0}`` do not depend on ``reach_scale`` (``scale_reach``): on the grid
    they agree but for interpolation at the boundary, while the positive values grow."""
    scaled = solve(
        problem,
        resolution=151,
        control_points=CFG.control_points,
        disturbance_points=CFG.disturbance_points,
        tolerance=CFG.tolerance,
        reach_scale=10.0,
    )
    assert torch.equal(scaled.kernel, small.kernel)  # stage H has no reach term
    for name in ("V", "V_RA"):
        a, b = getattr(small, name), getattr(scaled, name)
        differ = ((a > 0) ^ (b > 0)).sum().item()
        assert differ <= 0.01 * ((a > 0) | (b > 0)).sum().item(), name  # boundary nodes only
        assert b.max() > 2 * a.max(), name


def test_default_grid_matches_oracle(default, oracle):
    kernel, ras = oracle
    vols = default.volumes()
    assert abs(vols["as_volume"] / kernel.area - 1) < 0.02
    assert abs(vols["ras_volume"] / ras.area - 1) < 0.02
    assert all(c.converged for c in default.convergence.values())


def _dilate(mask):
    """One-cell dilation of a 2-D boolean grid (8-neighbourhood)."""
    m = torch.nn.functional.max_pool2d(mask[None, None].float(), 3, stride=1, padding=1)
    return m[0, 0] > 0


def test_claim1_clbf_subset_ras_subset_ra(problem, small):
    cert = clbf.certify(problem, 3.16, 1.0, delta=0.02)
    assert cert is not None and cert.volume > 1.0
    nodes = small.grid.points().double().numpy()
    clbf_mask = torch.from_numpy(cert.contains(nodes))
    assert clbf_mask.sum() > 100
    assert (clbf_mask <= _dilate(small.ras_set)).all()
    assert (small.ras_set <= _dilate(small.ra_set)).all()
    assert small.grid.volume(clbf_mask) < small.volumes()["ras_volume"] < small.volumes()["ra_volume"]
    # the CLBF controller does the RAS task from its set against bang-bang disturbances
    gen = torch.Generator().manual_seed(1)
    x0 = torch.from_numpy(nodes.reshape(-1, 2)[clbf_mask.reshape(-1).numpy()])
    x0 = x0[torch.randperm(len(x0), generator=gen)[:100]]
    states = rollout(
        problem,
        x0,
        lambda x: torch.from_numpy(cert.control(x.numpy())),
        lambda x: 2.0 * torch.sign(torch.randn(len(x), 1, generator=gen, dtype=x.dtype)),
        300,
    )
    assert ras_task_success(problem, states, min_stay=50).all()


def test_switching_policy_rollouts(problem, small):
    gen = torch.Generator().manual_seed(0)
    x = problem.sample(4000, gen)
    inside = value_at(small, "V", x) > 0
    x_in, x_out = x[inside][:200], x[~inside][:200]
    assert len(x_in) == len(x_out) == 200
    pi = GridSwitchingPolicy(small)
    steps = 200
    states = rollout(problem, torch.cat((x_in, x_out)), pi.control, pi.disturbance, steps)
    success = ras_task_success(problem, states, min_stay=50)
    assert success[:200].float().mean() >= 0.99
    assert ras_task_success(problem, states)[200:].float().mean() <= 0.01  # literal protocol, outside

    def bang_bang(x):
        return torch.where(torch.rand(len(x), 1, generator=gen) < 0.5, -2.0, 2.0)

    states = rollout(problem, x_in, pi.control, bang_bang, steps)
    assert ras_task_success(problem, states, min_stay=50).float().mean() >= 0.99
    assert reached_target(problem, states).all()


def test_rollout_checks_protocol(problem):
    # a state that sits in T forever succeeds; one that starts unsafe fails; leaving T at the end fails
    x = torch.tensor([[0.0, 0.0], [3.0, 0.0], [0.9, 1.0]])
    states = rollout(problem, x, lambda z: torch.zeros(len(z), 1), lambda z: torch.zeros(len(z), 1), 20)
    assert ras_task_success(problem, states).tolist() == [True, False, False]
    assert reached_target(problem, states).tolist() == [True, False, True]
    assert math.isclose(float(states[-1, 2, 0]), 0.9 + 20 * 0.1 * 1.0, rel_tol=1e-5)


def test_a_saved_grid_solution_is_reused_only_for_the_same_problem_and_settings(tmp_path, monkeypatch):
    """``solve_from_config(cache=)``: the second call loads what the first solved; other settings,
    constants or dynamics solve again (and replace the file)."""
    from ras_torchrl.tabular import solver

    cfg = {**CFG, "resolution": 41, "device": "cpu"}
    path = tmp_path / "grid_reference.pt"
    p = envs.get_problem("double_integrator")
    first = solver.solve_from_config(p, cfg, cache=path, gamma=0.95)
    assert path.is_file()
    solves = []
    real_solve = solver.solve
    monkeypatch.setattr(solver, "solve", lambda *a, **k: solves.append(k) or real_solve(*a, **k))
    again = solver.solve_from_config(p, cfg, cache=path, gamma=0.95, progress=True)
    solver.solve_from_config(p, cfg, cache=path, gamma=0.95, device=torch.device("cpu"))  # as the pipeline
    assert solves == []
    for key in ("H_margin", "H", "H_g", "V", "V_RA"):
        assert torch.equal(getattr(again, key), getattr(first, key))
    assert again.volumes() == first.volumes() and again.convergence == first.convergence

    solver.solve_from_config(p, cfg, cache=path, gamma=0.9)  # another discount
    assert len(solves) == 1
    other = envs.get_problem("double_integrator", d_max=1.0)  # another constant
    solver.solve_from_config(other, cfg, cache=path, gamma=0.9)
    assert len(solves) == 2

    solver.solve_from_config(p, cfg, cache=path, gamma=0.9)  # p's again, saved over other's
    assert len(solves) == 3

    class Faster(type(p)):  # the same name and constants, other dynamics (an edited user class)
        def step(self, x, u, d):
            return super().step(x, 2 * u, d)

    assert solver._key(Faster(), {"gamma": 0.9}) == solver._key(p, {"gamma": 0.9})
    solver.solve_from_config(Faster(), cfg, cache=path, gamma=0.9)  # only the fingerprint differs
    assert len(solves) == 4
    solver.solve_from_config(Faster(), cfg, cache=path, gamma=0.9)  # now saved: loaded
    assert len(solves) == 4
    path.write_bytes(b"not a solution")  # unreadable: a warning, and solved again
    solver.solve_from_config(p, cfg, cache=path, gamma=0.95)
    assert len(solves) == 5


def test_value_iteration_runs_until_the_set_stops_growing():
    """A slow reach is worth ``gamma^t g``, below the tolerance after about 130 steps at gamma
    0.95: on the boat (examples/shear_current.py, reaches of 115-160 steps) the tolerance alone
    stops V while its set still grows. With ``set_patience`` the set is about the one a discount
    that keeps those values large (0.995) gives; the sets do not depend on the discount."""
    from examples.shear_current import ShearCurrent

    boat = ShearCurrent()
    kw = dict(resolution=81, control_points=3, disturbance_points=2, with_ra=False, tolerance=1e-4)
    truncated = solve(boat, gamma=0.95, **kw).volumes()["ras_volume"]
    settled = solve(boat, gamma=0.95, set_patience=10, **kw)
    reference = solve(boat, **{**kw, "tolerance": 1e-7}, gamma=0.995, set_patience=10).volumes()["ras_volume"]
    assert truncated < 0.9 * reference
    # within the grid's own error: interpolation between nodes erodes slow reaches more at 0.95
    assert 0.95 * reference < settled.volumes()["ras_volume"] <= 1.01 * reference
    assert settled.convergence["V"].converged
