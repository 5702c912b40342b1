"""The evaluation's adversaries (ras_torchrl/verification/): they find what the grid says exists,
their failures are real, the strongest summary, the best response's direction, the report."""

from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf
from torch import nn

from envs import get_problem
from ras_torchrl.config import load_group
from ras_torchrl.data import sample_where
from ras_torchrl.report import write_report
from ras_torchrl.rollout import ras_task_success, rollout
from ras_torchrl.tabular import policies
from ras_torchrl.tabular.solver import solve
from ras_torchrl.verification.arena import Arena
from ras_torchrl.verification.attack import Attack, OpenLoop, play
from ras_torchrl.verification.best_response import BestResponseSettings, train_best_response
from ras_torchrl.verification.claims import policy_metrics, strongest
from ras_torchrl.verification.falsifier import GradientSettings, gradient_falsify, smooth_robustness

DI = get_problem("double_integrator")


def no_disturbance(x):
    return torch.zeros(*x.shape[:-1], DI.disturbance_dim)


@pytest.fixture(scope="module")
def grid():
    """The double integrator's grid solution (coarse) and its greedy pi_RAS."""
    ref = solve(DI, resolution=101, control_points=7, disturbance_points=5, tolerance=1e-4)
    return ref, policies.GridSwitchingPolicy(ref)


def test_strongest_adversary_falsifies_what_the_grid_says_it_must(grid):
    """A V that claims the whole box: starts outside the grid's RAS set where the grid's own pi_RAS
    succeeds against the learned (here: no) disturbance must fail against a strong adversary, and
    every failure it reports replays to a failure; inside the grid's set it finds (almost) none."""
    ref, pi = grid
    steps, gen = 100, torch.Generator().manual_seed(0)
    x = DI.sample(600, generator=gen)
    v = policies.value_at(ref, "V", x)
    outside, inside = x[v < -0.05][:150], x[v > 0.05][:20]  # all claimed by V = 1
    naive_ok = ras_task_success(DI, rollout(DI, outside, pi.control, no_disturbance, steps))
    overclaimed = outside[naive_ok][:30]
    assert len(overclaimed) == 30 and len(inside) == 20
    arena = Arena(DI, steps, no_disturbance, generator=gen)  # the default budget
    names = ("learned", "gradient")
    for starts, most, at_most in ((overclaimed, 0.85, 1.0), (inside, 0.0, 0.1)):
        attacks = {"learned": arena.attack("learned", pi.control, starts)}
        attacks["gradient"] = arena.attack("gradient", pi.control, starts, attacks["learned"])
        summary, _ = strongest(attacks, names)
        falsified = float((~summary.success).float().mean())
        assert most <= falsified <= at_most, falsified
        # every counterexample is real: its exact sequence, re-rolled, fails again
        bad = ~summary.success
        d = summary.disturbances[:, bad]
        replay = rollout(DI, starts[bad], pi.control, OpenLoop(d), steps)
        assert not ras_task_success(DI, replay).any()
        assert (d.abs() <= DI.d_max).all()


def test_gradient_search_is_batched_over_restarts_and_stops_when_falsified():
    """Restart 0 is the given attack's sequence: its failures are kept without a search; the
    result is a replay of the sequences found (``play`` of an ``OpenLoop``)."""
    gen = torch.Generator().manual_seed(0)
    x0 = DI.sample(64, generator=gen)

    def pd(x):  # a smooth, weak controller towards the origin
        return 3 * torch.tanh(-(x[..., :1] + x[..., 1:]) / 3)

    steps = 60
    first = play(DI, x0, pd, no_disturbance, steps)
    s = GradientSettings(iterations=3, restarts=3, batch=50)  # several chunks of starts
    attack = gradient_falsify(DI, pd, x0, steps, s, gen, first)
    assert attack.disturbances.shape == (steps, 64, 1)
    assert (attack.success <= first.success).all()  # never worse than restart 0
    again = play(DI, x0, pd, OpenLoop(attack.disturbances), steps)
    assert torch.equal(again.success, attack.success)
    # the soft robustness bounds the exact one from below: positive => the RAS task is done
    states = rollout(DI, x0, pd, OpenLoop(attack.disturbances), steps)
    rob = smooth_robustness(DI, states, 0.05)
    assert (ras_task_success(DI, states)[rob > 0]).all()


def test_gradient_search_runs_until_it_stops_finding_failures():
    """The search's budget follows from the policy: a weak controller is falsified from every
    start in a few steps; a strong one is searched until ``patience`` steps in a row find nothing
    new, well before the cap; the history counts the starts falsified after each step."""
    gen = torch.Generator().manual_seed(0)
    steps = 60
    s = GradientSettings(iterations=200, patience=5, restarts=2)

    def weak(x):  # drives the state out of the box
        return torch.full_like(x[..., :1], 3.0)

    x0 = DI.sample(32, generator=gen)
    attack = gradient_falsify(DI, weak, x0, steps, s, gen)
    assert not attack.success.any() and attack.history[-1] == 32 and len(attack.history) <= 3

    ref = solve(DI, resolution=101, control_points=7, disturbance_points=5, tolerance=1e-4)
    pi = policies.GridSwitchingPolicy(ref)
    x = DI.sample(400, generator=gen)
    inside = x[policies.value_at(ref, "V", x) > 0.2][:24]  # deep inside the true RAS set
    attack = gradient_falsify(DI, pi.control, inside, steps, s, gen)
    history = attack.history
    assert s.patience < len(history) < s.iterations  # stopped by patience, not by the cap
    assert history == sorted(history) and history[-1] == history[-1 - s.patience]
    assert int((~attack.success).sum()) <= 2  # the exact set holds (up to the grid's resolution)


def test_a_trajectory_that_diverges_after_leaving_the_safe_set_still_fails():
    """Only the finite prefix is judged: a run that leaves the box and then overflows is a real
    counterexample (the search keeps it), one that is never finite is none."""
    from ras_torchrl.verification.falsifier import _window_robustness

    x0 = torch.zeros(4, 2)
    s = GradientSettings()
    d = torch.zeros(80, 4, 1)

    def runaway(x):  # full throttle, then inf once out of the box: safe, unsafe, then not finite
        out = torch.full_like(x[..., :1], 3.0)
        return torch.where(DI.safety_margin(x)[..., None] <= 0, torch.inf, out)

    _, fail = _window_robustness(DI, runaway, x0, d, s, steps=80)
    assert fail.all()

    def broken(x):  # not finite from the first step, never unsafe before that
        return torch.full_like(x[..., :1], torch.nan)

    rob, fail = _window_robustness(DI, broken, x0, d, s, steps=80)
    assert not fail.any() and torch.isinf(rob).all()


def test_strongest_is_success_against_every_adversary():
    t = torch.tensor
    attacks = {
        "a": Attack(t([True, True, False, True]), t([True, True, True, False]), torch.zeros(3, 4, 1)),
        "b": Attack(t([True, False, True, True]), t([True, True, False, True]), torch.ones(3, 4, 1)),
    }
    summary, first = strongest(attacks, ("a", "b"))
    assert summary.success.tolist() == [True, False, False, True]
    assert summary.reached.tolist() == [True, True, False, False]
    assert first.tolist() == [0, 1, 0, 0]
    assert summary.disturbances[:, 1].eq(1).all() and summary.disturbances[:, 2].eq(0).all()


def test_best_response_trains_the_disturbance_against_a_frozen_control():
    """No control (u = 0, a frozen module): from rest in T the unperturbed system stays, and a
    best response of a few hundred updates learns to push it out; the control is never trained."""
    control = nn.Linear(2, 1)
    nn.init.zeros_(control.weight), nn.init.zeros_(control.bias)
    before = [q.clone() for q in control.parameters()]
    algo = load_group(Path(__file__).resolve().parents[1] / "conf" / "algo" / "ddpg.yaml")
    algo.network.update(actor_hidden=[16], critic_hidden=[32, 32])
    algo.collector.update(num_envs=32, frames_per_batch=256, updates_per_batch=8, init_random_frames=512)
    for stage in ("H", "V"):
        algo.stages[stage].update(batch_size=128, tau=0.05)
    torch.manual_seed(0)
    disturbance = train_best_response(DI, control, BestResponseSettings(algo, updates=150))
    x0 = torch.stack((torch.linspace(-0.5, 0.5, 50), torch.zeros(50)), 1)
    steps = 60
    assert ras_task_success(DI, rollout(DI, x0, control, no_disturbance, steps)).all()
    attack = play(DI, x0, control, disturbance, steps)
    assert attack.success.float().mean() < 0.2
    assert (attack.disturbances.abs() <= DI.d_max).all()
    assert all(torch.equal(a, b) for a, b in zip(before, control.parameters()))


def test_sample_where_returns_what_it_finds_and_warns(caplog):
    gen = torch.Generator().manual_seed(0)
    x = sample_where(DI, lambda x: DI.target_margin(x) > 0, 100, gen)
    assert x.shape == (100, 2) and (DI.target_margin(x) > 0).all()
    with caplog.at_level("WARNING"):
        none = sample_where(DI, lambda x: x[..., 0] > 10, 5, gen, max_draws=10_000, what="nowhere")
    assert none.shape == (0, 2) and "found 0 of 5 states in nowhere" in caplog.text


def test_report_has_the_adversary_table_curves_and_counterexamples(tmp_path):
    names = ["learned", "gradient"]
    metrics = {"eval_adversaries": names, "eval_steps": 20, "eval_n_inside": 3, "eval_n_outside": 2}
    for s in ("", "_gradient", "_strongest"):
        metrics |= {f"ras_accuracy{s}": 0.9, f"ras_success_rate{s}": 0.8, f"ra_success_rate{s}": 0.1}
    metrics |= {"grid_overclaim_share": 0.25, "grid_overclaim_falsified_strongest": 1.0, "updates_H": 30}
    logs = tmp_path / "logs" / "double_integrator_all" / "scalars"
    for stage in ("H", "V"):
        (logs / stage / "eval").mkdir(parents=True)
        (logs / stage / "eval" / "score.csv").write_text("10,0.1\n20,0.5\n30,0.7\n")
    x0 = torch.tensor([[0.5, 0.0], [-0.5, 1.0]])
    d = torch.full((2, 20, 1), 2.0)
    states = rollout(DI, x0, no_disturbance, OpenLoop(d.transpose(0, 1)), 20).transpose(0, 1)
    found = {"x0": x0, "disturbances": d, "start": torch.tensor([0, 2])}
    counterexamples = {
        "steps": 20,
        "adversaries": names,
        "ras": {
            "learned": found,
            "gradient": found,
            "strongest": {**found, "adversary": torch.tensor([1, 0])},
        },
    }
    counterexamples["ras"]["strongest"]["states"] = states
    torch.save(counterexamples, tmp_path / "counterexamples.pt")
    cfg = OmegaConf.create(
        {
            "stage": "eval",
            "seed": 0,
            "algo": {"critic": "value"},
            "logger": {"name": "csv"},
            "env": {"slice": {"dims": [0, 1], "point": [0, 0]}},
        }
    )
    text = write_report(tmp_path, DI, cfg, metrics, torch.load(tmp_path / "counterexamples.pt")).read_text()
    assert "| strongest | 0.900 | 0.800 |" in text and "| gradient |" in text
    assert "curves.png" in text and "counterexamples.png" in text and "0.250 of the starts" in text
    # pi_RAS succeeds from 0.8 of its own set's starts: below TRUSTED_SUCCESS, the report warns
    assert "**Warning: pi_RAS fails from 0.200 of the starts inside its own learned RAS set" in text
    for png in ("curves.png", "counterexamples.png"):
        assert (tmp_path / png).stat().st_size > 5_000


def test_the_precision_warning_appears_below_the_trusted_success_only():
    from ras_torchrl.report import TRUSTED_SUCCESS, precision_warning

    assert precision_warning({}) is None and precision_warning({"ras_success_rate": TRUSTED_SUCCESS}) is None
    assert "0.343 of the starts" in precision_warning({"ras_success_rate": 0.657})


class GridRA(nn.Module):
    """Stage-RA networks that claim exactly the grid's RA set, with a constant control and no
    disturbance (what :class:`~ras_torchrl.verification.set_quality.SetEvaluator` reads of a stage's
    networks)."""

    def __init__(self, ref, u: float):
        super().__init__()
        self.ref, self.u = ref, u
        self.anchor = nn.Parameter(torch.zeros(1))  # the networks' device

    def value(self):
        return lambda x: policies.value_at(self.ref, "V_RA", x)[..., None]

    def control_policy(self, x):
        return torch.full((*x.shape[:-1], 1), self.u)

    def disturbance_policy(self, x):
        return torch.zeros(*x.shape[:-1], 1)


def test_a_grid_score_counts_only_the_claims_the_policy_keeps():
    """With a grid, a stage's score is its IoU times the share of its claimed starts whose policy
    keeps the claim: the grid's own RA set scores 1 only with a policy that reaches T from it."""
    from ras_torchrl.verification.set_quality import SetEvaluator

    ref = solve(DI, resolution=101, control_points=7, disturbance_points=5, tolerance=1e-4)
    for u in (3.0, -3.0):  # full thrust one way: T is reached from the starts on one side only
        m = SetEvaluator(DI, "RA", 0.0, ref, n_states=400, steps=100)(GridRA(ref, u))
        assert m["ra_iou_vs_grid"] > 0.99  # the set is the grid's (interpolated between nodes)
        assert 0.05 < m["ra_precision"] < 0.95
        assert m["score"] == pytest.approx(m["ra_iou_vs_grid"] * m["ra_precision"])


def test_grid_figures_split_claim_2_errors_by_cause():
    """Against the exact set, an outside start where pi_RAS succeeds is either a start the learned
    set misses (inside the grid's set) or one the adversary let through (outside both)."""
    ok = torch.tensor([True, False, True, True, False, True])  # 2 inside starts, then 4 outside
    in_truth = torch.tensor([True, False, True, False, False, False])
    empty = torch.zeros(6, 0, 1)
    out = policy_metrics("ras", {"learned": Attack(ok, ok, empty)}, 2, in_truth)
    assert out["ras_accuracy"] == pytest.approx(2 / 6)
    assert out["grid_inside_failure_rate"] == 0.0  # both grid-RAS starts succeed
    assert out["grid_overclaim_falsified"] == 1.0  # the one overclaim fails
    assert out["grid_outside_success"] == pytest.approx(2 / 3)  # starts 3, 5 of 3, 4, 5
