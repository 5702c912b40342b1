"""Tubes from start boxes (ras_torchrl/verification/tubes.py): every reachable state lies in its
step's bounds, a stabilising feedback is certified with no horizon and survives the strongest
attacks, and a planted failure is never certified."""

import pytest
import torch
from test_bounds import LinearFeedback

from envs import get_problem
from ras_torchrl.networks import StageNetworks
from ras_torchrl.verification.attack import bang_bang, play
from ras_torchrl.verification.certify import SoundnessError
from ras_torchrl.verification.falsifier import GradientSettings, gradient_falsify
from ras_torchrl.verification.tubes import (
    Parallelotope,
    TubeCertificate,
    box_zonotope,
    certify_tubes,
    summarize_tubes,
    tube,
)

GEN = torch.Generator().manual_seed(0)


@pytest.mark.parametrize("problem", ["double_integrator", "vtol"])
def test_every_reachable_state_is_inside_its_steps_bounds(problem):
    """Sampled starts of each box under sampled vertex disturbances, step by step, for a linear
    feedback (the double integrator, through its saturation) and a fresh network (the VTOL)."""
    p = get_problem(problem)
    if problem == "vtol":
        torch.manual_seed(1)
        nets = StageNetworks(p, {"critic": "value", "actor_hidden": [32, 32], "critic_hidden": [32, 32],
                                 "activation": "silu", "ensemble": 1, "asinh_scale": 0.0,
                                 "corners": 0}).double()  # fmt: skip
        policy, width, steps = nets.control_policy, 0.01, 8
    else:
        policy, width, steps = LinearFeedback(p), 0.05, 30
    n, per = 6, 128
    centre = p.sample(n, generator=GEN).double()
    half = width * (p.sample_high - p.sample_low).double() / 2
    t = tube(p, policy, box_zonotope(centre - half, centre + half), steps, max_generators=p.state_dim + 8)
    x = centre + half * (2 * torch.rand(per, n, p.state_dim, generator=GEN, dtype=torch.float64) - 1)
    d_lo, d_hi = p.disturbance_low.double(), p.disturbance_high.double()
    with torch.no_grad():
        for s in range(steps + 1):
            known = torch.isfinite(t.lower[s]).all(-1)  # a tube stops once every one has left C
            assert s > 2 or known.all(), f"step {s} not bounded"
            inside = ((x >= t.lower[s]) & (x <= t.upper[s])).all(-1) | ~known
            assert bool(inside.all()), f"step {s}: {int((~inside).sum())} states outside their tube"
            vertex = torch.rand(per, n, p.disturbance_dim, generator=GEN) < 0.5
            x = p.step(x, policy(x), torch.where(vertex, d_hi, d_lo))


def test_a_parallelotope_holds_what_it_is_built_around():
    c = torch.randn(5, 3, generator=GEN, dtype=torch.float64)
    G = torch.randn(5, 3, 7, generator=GEN, dtype=torch.float64)
    for basis in ("largest", "principal", "axes"):
        w = Parallelotope.around((c, G), 0.1, basis)
        assert bool(w.holds(c, G).all()), basis
        assert not bool(w.holds(c, 2 * G).all()), f"{basis}: a twice larger set is held too"
        e = 2 * torch.rand(1000, 7, generator=GEN, dtype=torch.float64) - 1
        pts = c[0] + e @ G[0].T  # points of the first zonotope, inside w: P^-1 (x - c) in the unit box
        assert bool((torch.linalg.solve(w.P, (pts - w.c).T).abs() <= 1).all())
    # a set that sticks out of w by a hair along one of its edges is not held
    w = Parallelotope.around((c, G), 0.0, "largest")
    edge = w.P[:, :1] * (1 + 1e-7)
    assert not bool(w.holds(w.c[None], edge[None]).all())
    assert bool(w.holds(w.c[None], (w.P[:, :1] * (1 - 1e-6))[None]).all())


@pytest.fixture(scope="module")
def feedback_tubes():
    p = get_problem("double_integrator")
    centre = (2 * torch.rand(40, 2, generator=GEN, dtype=torch.float64) - 1) * torch.tensor([0.6, 0.6])
    return p, centre, 0.01


def test_a_stabilising_feedback_is_certified_forever_and_survives_attacks(feedback_tubes):
    p, centre, w = feedback_tubes
    policy = LinearFeedback(p)
    cert = certify_tubes(p, policy, centre - w, centre + w, 100)
    assert cert.recurrent is not None and cert.return_step >= 1
    assert cert.forever.sum() >= 5, "too few boxes certified to check"
    assert bool((cert.forever <= cert.horizon).all()) and bool((cert.horizon <= (cert.entry <= 100)).all())
    boxes = cert.forever.nonzero().squeeze(1)
    x0 = centre[boxes] + w * (2 * torch.rand(10, len(boxes), 2, generator=GEN, dtype=torch.float64) - 1)
    x0 = x0.reshape(-1, 2).float()
    attacks = [play(p, x0, policy, bang_bang(p, GEN), 300)]
    with torch.enable_grad():
        attacks.append(
            gradient_falsify(p, policy, x0, 300, GradientSettings(iterations=20, patience=10), GEN)
        )
    for attack in attacks:
        assert bool(attack.success.all()), f"{int((~attack.success).sum())} certified starts fail"


def test_a_planted_failure_is_never_certified(feedback_tubes):
    """Full thrust towards the obstacle right of ``x1 = 0.1``: no box reaching past it is
    certified over the horizon, and fewer boxes are than without the failure."""
    p, centre, w = feedback_tubes
    clean = certify_tubes(p, LinearFeedback(p), centre - w, centre + w, 100)
    bad = certify_tubes(p, LinearFeedback(p, x1_bad=0.1), centre - w, centre + w, 100)
    assert not bad.horizon[centre[:, 0] + w > 0.1].any(), "a box holding the planted failure was certified"
    assert bad.horizon.sum() < clean.horizon.sum()


def test_a_counterexample_in_a_certified_box_is_a_soundness_error():
    """Over the same horizon, or for a box certified with no horizon; a start that failed within
    another horizon only marks its box falsified."""
    lower = torch.tensor([[0.0, 0.0], [1.0, 1.0]], dtype=torch.float64)
    cert = TubeCertificate(lower, lower + 1, 10, entry=torch.tensor([0, 11]),
                           horizon=torch.tensor([True, False]), forever=torch.tensor([False, False]),
                           recurrent=None, return_step=0, width=torch.zeros(11, 2), seconds=0.0)  # fmt: skip
    start = torch.tensor([[0.5, 0.5]])
    with pytest.raises(SoundnessError, match="1 counterexample starts lie in certified start boxes"):
        summarize_tubes(cert, start, 10)
    summary, status = summarize_tubes(cert, start, 50)
    assert status.tolist() == [-1, 0] and summary["falsified_boxes"] == 1
    cert.forever = cert.horizon.clone()
    with pytest.raises(SoundnessError):
        summarize_tubes(cert, start, 50)
