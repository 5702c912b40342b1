"""Set quality and the paper's claims for learned stages (paper Sec. V-C, PROBLEMS.md protocols).

- :class:`SetEvaluator`: per-stage score used while training (and to pick the best checkpoint):
  IoU with the tabular sets on 2-D problems, otherwise the net verified fraction of the predicted
  set against batched rollouts (states it claims correctly minus states it claims wrongly).
- :func:`evaluate_claims`: Claim 2 (set accuracy of ``{V > 0}``) and Claim 3 (RAS success of
  ``pi_RAS`` vs the RA policy), under the learned disturbance and under stronger adversaries
  (random bang-bang, sampled one-step worst case).
"""

from __future__ import annotations

import logging
from collections.abc import Callable

import torch

from envs import Problem

from .data import sample_in_target
from .networks import StageNetworks
from .policy import SwitchingPolicy
from .rollout import ras_task_success, reached_target, rollout
from .targets import transform_hg

log = logging.getLogger(__name__)
Policy = Callable[[torch.Tensor], torch.Tensor]


# ----------------------------------------------------------------- adversaries and sampling
#: adversaries of the evaluation besides the learned stage-V disturbance (``eval.adversaries``):
#: random vertices of the box, and the one-step worst case against the learned values
ADVERSARIES = ("bang_bang", "worst_case")


def check_adversaries(names, key: str = "adversaries") -> None:
    """A ``ValueError`` naming the entries of ``names`` that are not in :data:`ADVERSARIES`."""
    unknown = set(names) - set(ADVERSARIES)
    if unknown:
        raise ValueError(f"unknown {key} {sorted(unknown)}; valid: {', '.join(ADVERSARIES)}")


def bang_bang(problem: Problem, generator: torch.Generator) -> Policy:
    """A random vertex of the disturbance box at every step and state."""
    low, high = problem.disturbance_low, problem.disturbance_high

    def policy(x: torch.Tensor) -> torch.Tensor:
        shape = (*x.shape[:-1], problem.disturbance_dim)
        pick = (torch.rand(shape, generator=generator) < 0.5).to(x.device)
        return torch.where(pick, high.to(x), low.to(x))

    return policy


def disturbance_vertices(problem: Problem) -> torch.Tensor:
    """The ``2^m_d`` corners of the disturbance box, shape ``(2^m_d, m_d)``."""
    pairs = [torch.stack((lo, hi)) for lo, hi in zip(problem.disturbance_low, problem.disturbance_high)]
    return torch.cartesian_prod(*pairs).reshape(-1, problem.disturbance_dim)


def sampled_worst_case(
    problem: Problem,
    control: Policy,
    value: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
    learned: list[Policy],
    generator: torch.Generator,
    n_random: int = 4,
) -> Policy:
    """A one-step worst case over sampled disturbances: at each state the candidate ``d`` that
    minimises ``value(x, f(x, u, d))``, with ``u = control(x)`` (the disturbance sees the control,
    game order ``max_u min_d``). Candidates: the box's vertices, the ``learned`` policies' actions
    and ``n_random`` uniform draws. ``value(x [B, n], x_next [K, B, n]) -> [K, B]``."""
    vertices = disturbance_vertices(problem)
    low, high = problem.disturbance_low, problem.disturbance_high

    def policy(x: torch.Tensor) -> torch.Tensor:
        b, m = x.shape[0], problem.disturbance_dim
        candidates = [vertices.to(x)[:, None].expand(-1, b, -1), *(pi(x)[None] for pi in learned)]
        if n_random:
            r = torch.rand(n_random, b, m, generator=generator).to(x)
            candidates.append(low.to(x) + r * (high - low).to(x))
        d = torch.cat(candidates)  # [K, B, m_d]
        worst = value(x, problem.step(x, control(x), d)).argmin(0)  # [B]
        return d[worst, torch.arange(b, device=x.device)]

    return policy


def sample_where(
    problem: Problem, predicate, n: int, generator: torch.Generator, device="cpu", max_draws: int = 1_000_000
):
    """Up to ``n`` states uniform over ``{predicate(x)} ∩ box`` (batched rejection sampling) on
    ``device``; fewer if the set is too small to find ``n`` in ``max_draws`` draws."""
    found, count, drawn = [], 0, 0
    while count < n and drawn < max_draws:
        x = problem.sample(max(4 * n, 4096), generator=generator).to(device)
        drawn += len(x)
        x = x[predicate(x)]
        found.append(x)
        count += len(x)
    return torch.cat(found)[:n]


def nets_device(nets: StageNetworks) -> torch.device:
    return next(nets.parameters()).device


def balanced_accuracy(pred: torch.Tensor, outcome: torch.Tensor) -> float:
    """Mean of the recalls of the outcome classes present in the sample."""
    recalls = [
        float((pred[outcome == cls] == cls).float().mean()) for cls in (True, False) if (outcome == cls).any()
    ]
    return sum(recalls) / len(recalls)


def net_verified_fraction(pred: torch.Tensor, outcome: torch.Tensor) -> float:
    """``(TP - FP) / n``: the share of sampled states the learned set claims correctly, minus the
    share it claims wrongly. 0 for an empty set; unlike the balanced accuracy, it cannot be
    maximised by an empty set while the policy still fails everywhere."""
    return float(((pred & outcome).float().sum() - (pred & ~outcome).float().sum()) / len(pred))


# ----------------------------------------------------------------- per-stage set quality
class SetEvaluator:
    """Score of a stage's learned set while training.

    Args:
        problem: the game.
        stage: ``"H"``, ``"V"`` or ``"RA"``.
        hg_threshold: kernel threshold of ``H_g`` (stages H and V).
        reference: a tabular solution (2-D problems): the score is the IoU with its set.
        h_nets: stage V: the stage-H networks (for ``pi_RAS``).
        n_states, steps: rollout sample size and horizon when there is no reference.
    """

    def __init__(
        self,
        problem: Problem,
        stage: str,
        hg_threshold: float,
        reference=None,
        h_nets: StageNetworks | None = None,
        n_states: int = 1000,
        steps: int = 200,
        seed: int = 0,
    ):
        self.problem, self.stage, self.hg_threshold = problem, stage, float(hg_threshold)
        self.reference, self.h_nets = reference, h_nets
        self.n_states, self.steps, self.seed = n_states, steps, seed

    def predicted(self, nets: StageNetworks, x: torch.Tensor) -> torch.Tensor:
        w = nets.value()(x).squeeze(-1)
        if self.stage == "H":
            return transform_hg(w, self.problem.target_margin(x), self.hg_threshold) > 0
        return w > 0

    def __call__(self, nets: StageNetworks) -> dict:
        name = {"H": "as", "V": "ras", "RA": "ra"}[self.stage]
        if self.reference is not None:
            nodes = self.reference.grid.points()
            pred = self.predicted(nets, nodes)
            true = {"H": self.reference.kernel, "V": self.reference.ras_set, "RA": self.reference.ra_set}[
                self.stage
            ]
            iou = float((pred & true).sum() / (pred | true).sum().clamp(min=1))
            return {
                "score": iou,
                f"{name}_iou_vs_grid": iou,
                f"{name}_volume": self.reference.grid.volume(pred),
            }
        gen = torch.Generator().manual_seed(self.seed)
        p = self.problem
        if self.stage == "H":
            x0 = sample_in_target(p, self.n_states, gen)
        else:
            x0 = p.sample(self.n_states, generator=gen)
        x0 = x0.to(nets_device(nets))
        control = nets.control_policy
        if self.stage == "V":
            control = SwitchingPolicy(p, self.h_nets, nets, self.hg_threshold)
        states = rollout(p, x0, control, nets.disturbance_policy, self.steps)
        if self.stage == "H":  # stay in T ∩ C at every step
            outcome = ras_task_success(p, states, min_stay=self.steps + 1)
        else:
            outcome = (ras_task_success if self.stage == "V" else reached_target)(p, states)
        pred = self.predicted(nets, x0)
        return {
            "score": net_verified_fraction(pred, outcome),
            f"{name}_balanced_accuracy": balanced_accuracy(pred, outcome),
            f"{name}_precision": float(outcome[pred].float().mean()) if pred.any() else 0.0,
            f"{name}_predicted_fraction": float(pred.float().mean()),
        }


# ----------------------------------------------------------------- the paper's claims
def evaluate_claims(
    problem: Problem,
    h_nets: StageNetworks,
    v_nets: StageNetworks,
    ra_nets: StageNetworks | None,
    hg_threshold: float,
    n_inside: int = 1000,
    n_outside: int = 1000,
    steps: int = 500,
    seed: int = 0,
    adversaries: tuple[str, ...] = ("bang_bang", "worst_case"),
    worst_case_samples: int = 4,
) -> dict:
    """Claim 2 (accuracy of ``{V > 0}``) and Claim 3 (success of ``pi_RAS`` vs RA), PROBLEMS.md.

    The adversary is the learned stage-V disturbance policy (as the paper); the same figures
    under the other ``adversaries`` (see :data:`ADVERSARIES`) get the adversary's name as suffix,
    e.g. ``ras_accuracy_worst_case``. Each policy, ``pi_RAS`` or RA, meets the same adversary rule.
    """
    gen = torch.Generator().manual_seed(seed)
    v = v_nets.value()
    in_ras = lambda x: v(x).squeeze(-1) > 0  # noqa: E731
    device = nets_device(v_nets)
    x_in = sample_where(problem, in_ras, n_inside, gen, device)
    x_out = sample_where(problem, lambda x: ~in_ras(x), n_outside, gen, device)
    n_in, n_out = len(x_in), len(x_out)
    out: dict = {"eval_steps": steps, "eval_n_inside": n_in, "eval_n_outside": n_out}
    if n_in < n_inside:
        log.warning("the learned RAS set is (nearly) empty: %d of %d starts found inside it", n_in, n_inside)
    rate = lambda ok: float(ok.float().mean()) if ok.numel() else None  # noqa: E731
    pi_ras = SwitchingPolicy(problem, h_nets, v_nets, hg_threshold)

    def ras_value(x: torch.Tensor, x_next: torch.Tensor) -> torch.Tensor:
        """The value ``pi_RAS`` follows from ``x``: H where ``x`` is in the learned kernel, else V
        (each network only at the states that use it)."""
        in_kernel = pi_ras.hg(x) > 0
        out = x_next.new_empty(x_next.shape[:-1])
        out[:, in_kernel] = pi_ras.h_value(x_next[:, in_kernel]).squeeze(-1)
        out[:, ~in_kernel] = v(x_next[:, ~in_kernel]).squeeze(-1)
        return out

    learned = [v_nets.disturbance_policy, h_nets.disturbance_policy]
    make_adversary = {  # control policy -> disturbance policy
        "": lambda control: v_nets.disturbance_policy,
        "_bang_bang": lambda control: bang_bang(problem, gen),
        "_worst_case": lambda control: sampled_worst_case(
            problem, control, ras_value, learned, gen, worst_case_samples
        ),
    }
    check_adversaries(adversaries)
    for suffix in ("", *(f"_{a}" for a in adversaries)):
        states = rollout(problem, torch.cat((x_in, x_out)), pi_ras, make_adversary[suffix](pi_ras), steps)
        success = ras_task_success(problem, states)
        pred = torch.arange(n_in + n_out, device=success.device) < n_in
        out[f"ras_accuracy{suffix}"] = rate(success == pred)
        out[f"ras_success_rate{suffix}"] = rate(success[:n_in])
        out[f"ras_outside_failure_rate{suffix}"] = rate(~success[n_in:])
        if ra_nets is not None:
            pi_ra = ra_nets.control_policy
            states = rollout(problem, x_in, pi_ra, make_adversary[suffix](pi_ra), steps)
            out[f"ra_success_rate{suffix}"] = rate(ras_task_success(problem, states))
            out[f"ra_reach_rate{suffix}"] = rate(reached_target(problem, states))
    return out
