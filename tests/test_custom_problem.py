"""User-defined problems: registration, contract checks, both envs, the CLI on examples/dubins_wind.py."""

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from cli import TINY_NETS, run_cli
from omegaconf import OmegaConf

import envs
from envs import Problem, ProblemError, get_problem, register_problem, validate_problem
from examples.dubins_wind import DubinsWind

ROOT = Path(__file__).resolve().parents[1]
DUBINS = "env.problem=examples.dubins_wind:DubinsWind"


@pytest.fixture(autouse=True)
def registry():
    """Every test starts and ends with the built-in registry (plus DubinsWind)."""
    saved = dict(envs.PROBLEMS)
    register_problem(DubinsWind, replace=True)  # the README's copy may hold the name
    yield
    envs.PROBLEMS.clear()
    envs.PROBLEMS.update(saved)


@dataclasses.dataclass(frozen=True)
class Drift(Problem):
    """A 1-D-actuated point in the plane: ``x' = x + dt*(u + d)``, ``y' = y``."""

    name = "drift_test"
    state_names = ("x", "y")
    control_names = ("u",)
    disturbance_names = ("d",)

    u_max: float = 1.0
    steps: int = 3

    @property
    def control_bounds(self):
        return (-self.u_max,), (self.u_max,)

    @property
    def disturbance_bounds(self):
        return (-0.5,), (0.5,)

    @property
    def sample_bounds(self):
        return (-2.0, -2.0), (2.0, 2.0)

    def _step(self, x, u, d):
        return self._stack((x[0] + self.dt * (u[0] + d[0]), x[1]))

    def target_margin(self, x):
        return 0.5 - self._coords(x)[0].abs()

    def safety_margin(self, x):
        c = self._coords(x)
        return torch.minimum(2.0 - c[0].abs(), 2.0 - c[1].abs())


def variant(cls_name, **attributes):
    """A subclass of ``Drift`` called ``cls_name`` with some class attributes (methods) replaced."""
    return dataclasses.dataclass(frozen=True)(
        type(cls_name, (Drift,), {"name": cls_name.lower(), **attributes})
    )


# ----------------------------------------------------------------- registry
def test_register_and_get_a_user_problem():
    assert register_problem(Drift) is Drift and envs.PROBLEMS["drift_test"] is Drift
    p = get_problem("drift_test", u_max=2, steps=5.0, dt=0.05)
    assert p.u_max == 2.0 and isinstance(p.steps, int) and p.steps == 5 and p.dt == 0.05
    assert envs.problem_class("drift_test") is Drift
    register_problem(Drift)  # the same class again: fine
    other = variant("Other", name="drift_test")
    with pytest.raises(ProblemError, match="already registered"):
        register_problem(other)
    assert register_problem(other, replace=True) is other and envs.PROBLEMS["drift_test"] is other
    with pytest.raises(ValueError, match="unknown constant"):
        get_problem("drift_test", nope=1.0)
    with pytest.raises(ValueError, match="must be an integer"):
        get_problem("drift_test", steps=2.5)
    # the decorator form
    dec = register_problem(replace=True)(variant("Decorated"))
    assert envs.PROBLEMS["decorated"] is dec
    # get_problem of the example with a tuple constant, and the built-ins pass the checks
    assert get_problem("dubins_wind", target_center=[0, 1]).target_center == (0.0, 1.0)
    for name in ("double_integrator", "harvester", "vtol", "dubins_wind"):
        validate_problem(get_problem(name))


def test_pettingzoo_and_torchrl_envs_run_a_user_problem():
    from pettingzoo.test import parallel_api_test
    from torchrl.envs.utils import check_env_specs

    parallel_api_test(envs.make_parallel_env("dubins_wind", max_steps=10, wind_max=0.1), num_cycles=20)
    par = envs.make_parallel_env("dubins_wind", max_steps=3)
    obs, infos = par.reset(seed=0)
    assert obs["control"].shape == (3,) and "safety_margin" in infos["disturbance"]
    obs, rewards, *_ = par.step({"control": [2.0], "disturbance": [0.15, -0.15]})
    assert rewards["control"] == -rewards["disturbance"]
    env = envs.make_torchrl_env("dubins_wind", num_envs=4, max_steps=5, seed=0)
    check_env_specs(env)
    td = env.rollout(5)
    assert td["next", "control", "observation"].shape == (4, 5, 1, 3)
    assert td["disturbance", "action"].shape == (4, 5, 1, 2)
    # theta stays wrapped
    assert (td["next", "control", "observation"][..., 2].abs() <= math.pi).all()


# ----------------------------------------------------------------- contract checks
def _no_step():
    @dataclasses.dataclass(frozen=True)
    class NoStep(Problem):
        name = "no_step"
        state_names = ("x", "y")
        control_names = ("u",)
        disturbance_names = ("d",)
        control_bounds = property(lambda self: ((-1.0,), (1.0,)))
        disturbance_bounds = property(lambda self: ((-1.0,), (1.0,)))
        sample_bounds = property(lambda self: ((-1.0, -1.0), (1.0, 1.0)))
        target_margin = Drift.target_margin
        safety_margin = Drift.safety_margin

    return NoStep


CONTRACT_CASES = [
    (_no_step(), r"NoStep must implement _step"),
    (
        variant("SuperStep", _step=lambda self, x, u, d: Problem._step(self, x, u, d)),
        r"must implement _step",
    ),
    (
        variant("WrongShape", target_margin=lambda self, x: Drift.target_margin(self, x)[..., None]),
        r"WrongShape\.target_margin returned shape \(64, 1\), expected \(64,\)",
    ),
    (
        variant("NaNMargin", safety_margin=lambda self, x: torch.log(self._coords(x)[0])),
        r"NaNMargin\.safety_margin returned \d+ non-finite value",
    ),
    (
        variant("WrongStep", _step=lambda self, x, u, d: x[:1].movedim(0, -1)),
        r"WrongStep\._step returned shape \(64, 1\), expected \(64, 2\)",
    ),
    (
        variant("Float64", target_margin=lambda self, x: Drift.target_margin(self, x).double()),
        r"Float64\.target_margin returned dtype torch\.float64 for torch\.float32 states",
    ),
    (
        variant("Raises", safety_margin=lambda self, x: x.foo),
        r"Raises\.safety_margin raised AttributeError",
    ),
    (
        variant("BadBox", control_bounds=property(lambda self: ((1.0,), (-1.0,)))),
        r"BadBox\.control_bounds: dimension 0 needs low < high",
    ),
    (
        variant("ShortBox", sample_bounds=property(lambda self: ((-1.0,), (1.0,)))),
        r"ShortBox\.sample_bounds needs 2 numbers",
    ),
    (
        variant("BadAngle", angle_dims=(2,)),
        r"BadAngle\.angle_dims must be distinct state indices in \[0, 2\)",
    ),
    (variant("NarrowAngle", angle_dims=(1,)), r"NarrowAngle\.sample_bounds: angle dimension 1 .* 2\*pi"),
    (variant("NoNames", control_names=()), r"NoNames\.control_names must be a non-empty tuple"),
]


@pytest.mark.parametrize("cls, message", CONTRACT_CASES, ids=[c.__name__ for c, _ in CONTRACT_CASES])
def test_contract_errors_name_the_class_and_the_method(cls, message):
    with pytest.raises(ProblemError, match=message):
        register_problem(cls)
    assert cls.name not in envs.PROBLEMS


def test_missing_class_variable_and_missing_dataclass_decorator():
    del_name = type("NoName", (Problem,), {"state_names": ("x",), "control_names": ("u",)})
    with pytest.raises(ProblemError, match="NoName must set the class variable name"):
        validate_problem(del_name())

    class Undecorated(Drift):
        radius: float = 1.0

    with pytest.raises(ProblemError, match=r"Undecorated declares constants \['radius'\].*dataclass"):
        register_problem(Undecorated)


def test_loading_a_class_by_module_and_name(tmp_path, monkeypatch):
    (tmp_path / "my_module.py").write_text(
        "import dataclasses\nfrom examples.dubins_wind import DubinsWind\n\n"
        "@dataclasses.dataclass(frozen=True)\nclass Calm(DubinsWind):\n"
        "    name = 'calm'\n    wind_max: float = 0.05\n\n"
        "NOT_A_CLASS = 3\n"
    )
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    p = envs.problem_from_config("custom", "my_module:Calm", {"speed": 0.8})
    assert p.name == "calm" and p.wind_max == 0.05 and p.speed == 0.8 and envs.PROBLEMS["calm"] is type(p)
    with pytest.raises(ProblemError, match="env=custom needs the problem class"):
        envs.problem_from_config("custom", None, {})
    with pytest.raises(ProblemError, match="no module 'not_there'"):
        envs.problem_from_config("custom", "not_there:X", {})
    with pytest.raises(ProblemError, match=r"has no 'Windy'; problem classes in it: Calm, DubinsWind"):
        envs.problem_from_config("custom", "my_module:Windy", {})
    with pytest.raises(ProblemError, match="NOT_A_CLASS is not a subclass of envs.Problem"):
        envs.problem_from_config("custom", "my_module:NOT_A_CLASS", {})
    with pytest.raises(ProblemError, match="names a module"):
        envs.problem_from_config("custom", "my_module:dataclasses", {})
    # the dotted form: a mistyped class of a plain module, and a module without its class
    with pytest.raises(ProblemError, match=r"has no 'Windy'; problem classes in it: Calm, DubinsWind"):
        envs.problem_from_config("custom", "my_module.Windy", {})
    with pytest.raises(ProblemError, match=r"add the class: env.problem=examples.dubins_wind:<Class>"):
        envs.problem_from_config("custom", "examples.dubins_wind", {})


# ----------------------------------------------------------------- CLI
def cli(args, cwd=ROOT, check=True):
    return run_cli(["threads=1", *args], cwd, check, pythonpath=[ROOT])


def test_cli_rejects_a_broken_problem_before_any_work(tmp_path):
    (tmp_path / "broken.py").write_text(
        "from examples.dubins_wind import DubinsWind\n\n"
        "class Broken(DubinsWind):\n"
        "    def target_margin(self, x):\n        return super().target_margin(x)[:, None]\n"
    )
    run_dir = tmp_path / "run"
    proc = cli(
        ["env=custom", "env.problem=broken:Broken", f"hydra.run.dir={run_dir}"], cwd=tmp_path, check=False
    )
    assert proc.returncode != 0
    assert "Broken.target_margin returned shape (64, 1), expected (64,)" in proc.stderr
    assert not (run_dir / "checkpoints").exists()


def test_cli_tabular_on_the_3d_example(tmp_path):
    cli(
        [
            "env=custom",
            DUBINS,
            "algo=tabular",
            "algo.three_d.resolution=21",
            "progress_bar=false",
            f"hydra.run.dir={tmp_path}",
        ]
    )
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["resolution"] == [21, 21, 21] and all(m["converged"].values())
    assert m["num_disturbances"] == 4 and m["figure_slice"]["dims"] == [0, 1]
    assert 0 <= m["ras_volume"] <= m["ra_volume"] <= m["safe_volume"]
    values = np.load(tmp_path / "values.npz")
    assert values["V"].shape == (21, 21, 21) and len(values["axis_2"]) == 21
    assert values["axis_2"][-1] < math.pi  # periodic theta: no duplicate node at +pi
    for png in ("values_H_Hg.png", "ras_set.png", "ra_vs_ras.png"):
        assert (tmp_path / png).stat().st_size > 10_000


def test_cli_stage_all_on_the_3d_example_with_the_grid_reference(tmp_path):
    cli(
        [
            "env=custom",
            DUBINS,
            "stage=all",
            "experiment=quick",
            "logger=none",
            *TINY_NETS,
            "algo.stages.H.updates=40",
            "algo.stages.V.updates=40",
            "algo.stages.RA.updates=40",
            "algo.train.eval_interval=20",
            "algo.train.checkpoint_interval=20",
            "progress_bar=false",
            "eval.n_inside=10",
            "eval.n_outside=10",
            "eval.steps=20",
            "eval.train_states=32",
            "eval.train_steps=10",
            "eval.best_response.updates=20",
            "eval.gradient.iterations=1",
            "eval.grid.three_d.resolution=21",
            f"hydra.run.dir={tmp_path}",
        ]
    )
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["updates_H"] == m["updates_V"] == m["updates_RA"] == 40
    for key in ("as_iou_vs_grid", "ras_iou_vs_grid", "ras_accuracy"):
        assert 0 <= m[key] <= 1, key
    assert np.load(tmp_path / "values.npz")["V"].shape == (21, 21, 21)
    assert (tmp_path / "sets.png").is_file() and (tmp_path / "report.md").is_file()
    cfg = OmegaConf.load(tmp_path / "config.yaml")
    assert list(cfg.env.slice.point) == [0.0, 0.0, 0.0]  # the null slice point became the box centre


def test_the_held_out_examples_are_what_their_docstrings_say():
    """examples/shear_current.py and examples/pendulum_wall.py (the problems nobody tuned for):
    valid problems whose grid solutions have the features that make them tests of the default."""
    import math

    from examples.pendulum_wall import PendulumWall
    from examples.shear_current import ShearCurrent
    from ras_torchrl.tabular.policies import value_at
    from ras_torchrl.tabular.solver import solve

    boat, pendulum = ShearCurrent(), PendulumWall()
    for problem in (boat, pendulum):
        envs.validate_problem(problem)
    grid = solve(boat, resolution=81, control_points=3, disturbance_points=2, with_ra=False)
    v = grid.volumes()
    # the whole target is viable, and the RAS set is most of the safe set
    assert abs(v["as_volume"] - v["target_volume"]) < 0.05 * v["target_volume"]
    assert 0.6 * v["safe_volume"] < v["ras_volume"] < v["safe_volume"]
    # the far side is in the RAS set but slow: its value is that of a reach after over 100 steps
    far = torch.tensor([[-2.8, 0.5]])
    assert 0 < float(value_at(grid, "V", far)) < 0.95**100 * boat.target_radius
    grid = solve(pendulum, resolution=101, control_points=7, disturbance_points=3, with_ra=False)
    hanging = torch.tensor([[math.pi - 0.01, 0.0]])
    assert float(value_at(grid, "V", hanging)) > 0  # it swings up from rest, hanging down
    assert 0 < grid.volumes()["as_volume"] < grid.volumes()["target_volume"]


def test_the_lagged_cart_is_a_valid_problem_whose_thrust_stays_in_its_box():
    """examples/lagged_cart.py (written after the defaults were set): a valid problem whose
    thrust ``a`` never leaves the control box (the lag mixes it with the command), with a
    non-empty kernel inside the target and a RAS set far larger than it on the default 3-D grid
    (41 points per axis; at 31 the grid's diffusion empties both)."""
    from examples.lagged_cart import LaggedCart
    from ras_torchrl.tabular.solver import solve

    cart = LaggedCart()
    envs.validate_problem(cart)
    x = cart.sample(4096, generator=torch.Generator().manual_seed(0))
    for u in (-cart.u_max, cart.u_max):
        nxt = cart.step(x, torch.full((len(x), 1), u), torch.zeros(len(x), 1))
        assert (nxt[:, 2].abs() <= cart.u_max + 1e-6).all()
        assert ((nxt[:, 2] - x[:, 2]) * u >= -1e-6).all()  # the thrust moves towards the command
    v = solve(cart, resolution=41, control_points=3, disturbance_points=2, with_ra=False).volumes()
    assert 0 < v["as_volume"] <= v["target_volume"]
    assert 10 * v["target_volume"] < v["ras_volume"] < v["safe_volume"]
