"""The bound engine (ras_torchrl/verification/bounds.py, affine.py) and the grid certificate
(certify.py): every bound holds the values it bounds, for each operation and for networks
composed with the dynamics; a certified state never fails; a planted failure is never certified."""

import math

import pytest
import torch

from envs import get_problem
from ras_torchrl.networks import StageNetworks
from ras_torchrl.verification.attack import bang_bang, play
from ras_torchrl.verification.bounds import Box, UnboundedOperation
from ras_torchrl.verification.certify import CellGrid, all_inside, certify
from ras_torchrl.verification.falsifier import GradientSettings, gradient_falsify

GEN = torch.Generator().manual_seed(0)


def boxes(n=200, dims=2, scale=3.0, widths=(1e-3, 0.1, 2.0, 8.0)):
    """Random boxes, narrow to wider than a period of sin; and 64 points in each."""
    w = torch.tensor(widths, dtype=torch.float64)[torch.randint(len(widths), (n, dims), generator=GEN)]
    lo = (torch.rand(n, dims, generator=GEN, dtype=torch.float64) * 2 - 1) * scale
    hi = lo + w
    pts = lo + torch.rand(64, n, dims, generator=GEN, dtype=torch.float64) * w
    return lo, hi, pts


def assert_holds(box, values, what):
    assert isinstance(box, Box), f"{what}: not a Box"
    inside = (values >= box.lo) & (values <= box.hi)
    assert bool(inside.all()), f"{what}: {int((~inside).sum())} values outside their bounds"


UNARY = {
    "tanh": torch.tanh,
    "sigmoid": torch.sigmoid,
    "silu": torch.nn.functional.silu,
    "sin": torch.sin,
    "cos": torch.cos,
    "exp": lambda x: torch.exp(x / 3),
    "sinh": lambda x: torch.sinh(x / 3),
    "asinh": torch.asinh,
    "relu": torch.relu,
    "abs": torch.abs,
    "square": lambda x: x**2,
    "cube": lambda x: x**3,
    "sqrt": lambda x: torch.sqrt(x.abs() + 1),
    "wrap": lambda x: torch.remainder(x + math.pi, 2 * math.pi) - math.pi,
    "clamp": lambda x: torch.clamp(x, -1.0, 0.5),
    "neg_affine": lambda x: 2.0 - 3 * x,
}
BINARY = {
    "add": lambda a, b: a + b,
    "sub": lambda a, b: a - b,
    "mul": lambda a, b: a * b,
    "div": lambda a, b: a / (b.abs() + 1),
    "minimum": torch.minimum,
    "maximum": torch.maximum,
    "hypot": torch.hypot,
    "where": lambda a, b: torch.where(a >= b, a * 2, b - 1),
    "stack_sum": lambda a, b: torch.stack((a, b), dim=-1).sum(-1),
}


@pytest.mark.parametrize("affine", [False, True], ids=["interval", "affine"])
@pytest.mark.parametrize("name", sorted(UNARY))
def test_every_unary_bound_holds_its_values(name, affine):
    lo, hi, pts = boxes(dims=1)
    x = Box.inputs((lo, hi))[0] if affine else Box(lo, hi)
    assert_holds(UNARY[name](x), UNARY[name](pts), name)


@pytest.mark.parametrize("affine", [False, True], ids=["interval", "affine"])
@pytest.mark.parametrize("name", sorted(BINARY))
def test_every_binary_bound_holds_its_values(name, affine):
    lo, hi, pts = boxes(dims=2)
    x = Box.inputs((lo, hi))[0] if affine else Box(lo, hi)
    f = BINARY[name]
    assert_holds(f(x[..., 0], x[..., 1]), f(pts[..., 0], pts[..., 1]), name)


@pytest.mark.parametrize(
    "problem, corners",
    [("double_integrator", 0), ("harvester", 0), ("vtol", 0), ("dubins", 0), ("dubins", 4)],
)
def test_networks_composed_with_the_dynamics_are_bounded(problem, corners):
    """The stage value at the next state, ``W(f(x, pi(x), d))``, and the margins, over cells of
    the sampling box and the whole disturbance box, hold every sampled value (fresh networks;
    ``corners``: a policy that looks ahead over the box corners through the dynamics)."""
    if problem == "dubins":
        from examples.dubins_wind import DubinsWind

        p = DubinsWind()
    else:
        p = get_problem(problem)
    torch.manual_seed(1)
    nets = StageNetworks(p, {"critic": "value", "actor_hidden": [32, 32], "critic_hidden": [32, 32],
                             "activation": "silu", "ensemble": 1, "asinh_scale": 0.0,
                             "corners": corners}).double()  # fmt: skip
    if corners:  # a critic with a slope, so that the lookahead's choice varies over the cells
        torch.nn.init.normal_(nets.critic.module.net[-1].weight)
    n = 64
    low, high = p.sample_low.double(), p.sample_high.double()
    lower = low + torch.rand(n, p.state_dim, generator=GEN, dtype=torch.float64) * (high - low) * 0.95
    upper = torch.minimum(lower + (high - low) * 0.02, high)
    d_lo, d_hi = p.disturbance_low.double().expand(n, -1), p.disturbance_high.double().expand(n, -1)
    x, d = Box.inputs((lower, upper), (d_lo, d_hi))
    xs = lower + torch.rand(256, n, p.state_dim, generator=GEN, dtype=torch.float64) * (upper - lower)
    ds = d_lo + torch.rand(256, n, p.disturbance_dim, generator=GEN, dtype=torch.float64) * (d_hi - d_lo)

    def composite(x, d):
        nxt = p.step(x, nets.control_policy(x), d)
        return nets.value()(nxt).squeeze(-1), p.target_margin(nxt), p.safety_margin(x)

    with torch.no_grad():
        for box, values, what in zip(composite(x, d), composite(xs, ds), ("W(x+)", "g(x+)", "l(x)")):
            assert_holds(box, values, f"{problem} {what}")
            assert box.aff is not None or what == "l(x)", f"{what}: the affine form was lost"


def test_an_operation_without_a_rule_is_named():
    x = Box(torch.zeros(3), torch.ones(3))
    with pytest.raises(UnboundedOperation, match="floor"):
        torch.floor(x)


def test_all_inside_counts_every_cell_of_a_range():
    member = torch.zeros(6, 7, dtype=torch.bool)
    member[1:4, 2:6] = True
    first = torch.tensor([[1, 2], [1, 2], [0, 2], [3, 5]])
    last = torch.tensor([[3, 5], [3, 6], [3, 5], [3, 5]])
    assert all_inside(member, first, last).tolist() == [True, False, False, True]


class LinearFeedback(torch.nn.Module):
    """``u = clip(-k1 x1 - k2 x2)``, and ``u = +u_max`` (a planted failure) where ``x1 > x1_bad``."""

    def __init__(self, p, k=(10.0, 10.0), x1_bad=None):
        super().__init__()
        self.p, self.k, self.x1_bad = p, k, x1_bad

    def forward(self, x):
        u = -self.k[0] * x[..., :1] - self.k[1] * x[..., 1:]
        if self.x1_bad is not None:
            u = torch.where(x[..., :1] > self.x1_bad, torch.full_like(u, self.p.u_max), u)
        return torch.clamp(u, -self.p.u_max, self.p.u_max)


@pytest.fixture(scope="module")
def certified():
    p = get_problem("double_integrator")
    policy = LinearFeedback(p)
    return p, policy, certify(p, policy, cells=128**2, splits=1)


def test_certified_states_survive_the_strongest_attacks(certified):
    p, policy, cert = certified
    assert cert.stay.any() and cert.certified.sum() > cert.stay.sum(), "nothing to check"
    x0 = p.sample(20000, generator=GEN)  # float32, as the rollouts run
    x0 = x0[cert.contains(x0)][:300]
    steps = max(2 * cert.steps, 60)
    attacks = [play(p, x0, policy, bang_bang(p, GEN), steps)]
    with torch.enable_grad():
        attacks.append(
            gradient_falsify(p, policy, x0, steps, GradientSettings(iterations=30, patience=10), GEN)
        )
    for attack in attacks:
        assert bool(attack.success.all()), f"{int((~attack.success).sum())} certified starts fail"


def test_a_planted_failure_is_not_certified(certified):
    p, _, clean = certified
    bad = certify(p, LinearFeedback(p, x1_bad=0.3), cells=128**2, splits=1)
    grid = bad.grid
    lower, _ = grid.corners(torch.arange(grid.size))
    assert not bad.certified[lower[:, 0] > 0.3].any(), "a cell of the planted failure was certified"
    assert bad.certified.sum() < clean.certified.sum()


def test_cells_cover_the_sampling_box():
    p = get_problem("harvester")
    grid = CellGrid.over(p, 4**5)
    lower, upper = grid.corners(torch.arange(grid.size))
    assert grid.shape == (4,) * 5 and grid.periodic == (2,)
    torch.testing.assert_close(lower.min(0).values, p.sample_low.double())
    torch.testing.assert_close(upper.max(0).values, p.sample_high.double())
    assert math.isclose(
        grid.cell_volume * grid.size, float((p.sample_high - p.sample_low).prod()), rel_tol=1e-6
    )


def test_out_of_time_cells_are_never_certified():
    p = get_problem("double_integrator")
    cert = certify(p, LinearFeedback(p), cells=64**2, minutes=0.0)
    assert cert.bounded == 0 and not cert.certified.any() and not cert.stay.any()


def test_a_split_grid_certifies_at_least_its_parents(certified):
    """Children keep their parents' bounds or get tighter ones: every child of a certified cell of
    the coarse grid is certified on the split grid."""
    p, policy, fine = certified
    coarse = certify(p, policy, cells=128**2)
    assert fine.grid.shape == (256, 256) and coarse.grid.shape == (128, 128)
    kids = coarse.certified.view(128, 128).repeat_interleave(2, 0).repeat_interleave(2, 1).reshape(-1)
    assert bool(fine.certified[kids].all()) and fine.certified.sum() >= kids.sum()
