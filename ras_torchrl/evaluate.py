"""Set quality and the paper's claims for learned stages (paper Sec. V-C, PROBLEMS.md protocols).

- :class:`SetEvaluator`: per-stage score used while training (and to pick the best checkpoint):
  on 2-D and 3-D problems the IoU with the tabular sets times the precision of the set's claims
  under rollouts of its policy, otherwise the net verified fraction of the predicted set against
  batched rollouts (states it claims correctly minus states it claims wrongly).
- :func:`evaluate_claims`: Claim 2 (set accuracy of ``{V > 0}``) and Claim 3 (RAS success of
  ``pi_RAS`` vs the RA policy), under the learned disturbance, under the stronger adversaries of
  :mod:`ras_torchrl.adversaries`, and under all of them at once (:func:`strongest`); with the
  exact RAS set (the grid's, 2-D), which of the learned set's overclaims each adversary catches.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

import torch

from envs import Problem

from .adversaries import Arena, Attack, BestResponseSettings, GradientSettings, OpenLoop, switching_value
from .data import sample_where
from .networks import StageNetworks
from .policy import SwitchingPolicy
from .rollout import ras_task_success, reached_target, rollout
from .stages import stage as stage_record
from .targets import transform_hg

log = logging.getLogger(__name__)


# ----------------------------------------------------------------- helpers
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

    Without a grid: the net verified fraction of uniform starts (rollouts; :func:`net_verified_fraction`).
    With a grid (2-D and 3-D problems): the IoU of the learned set with the grid's, times the
    precision of its claims, the share of starts drawn inside the learned set from which the
    stage's policy keeps the claim (stays in ``T ∩ C``, does the RAS task, reaches ``T``): a set
    that matches the grid while its policy fails from its states scores low.

    Args:
        problem: the game.
        stage: ``"H"``, ``"V"`` or ``"RA"``.
        hg_threshold: kernel threshold of ``H_g`` (stages H and V).
        reference: a tabular solution (2-D and 3-D problems).
        h_nets: stage V: the stage-H networks (for ``pi_RAS``).
        n_states, steps: rollout sample size and horizon.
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
        self.problem, self.stage, self.hg_threshold = problem, stage_record(stage), float(hg_threshold)
        self.reference, self.h_nets = reference, h_nets
        self.n_states, self.steps, self.seed = n_states, steps, seed

    def predicted(self, nets: StageNetworks, x: torch.Tensor) -> torch.Tensor:
        w = nets.value()(x).squeeze(-1)
        if self.stage.kernel:
            return transform_hg(w, self.problem.target_margin(x), self.hg_threshold) > 0
        return w > 0

    def outcome(self, nets: StageNetworks, x0: torch.Tensor) -> torch.Tensor:
        """Whether the stage's policy keeps the stage's claim from each start ``x0``, against the
        learned disturbance: H stays in ``T ∩ C`` every step, V (``pi_RAS``) does the RAS task,
        RA reaches ``T`` safely."""
        p = self.problem
        control = nets.control_policy
        if self.stage.reach == "H_g":
            control = SwitchingPolicy(p, self.h_nets, nets, self.hg_threshold)
        states = rollout(p, x0, control, nets.disturbance_policy, self.steps)
        if self.stage.kernel:
            return ras_task_success(p, states, min_stay=self.steps + 1)
        return (ras_task_success if self.stage.reach == "H_g" else reached_target)(p, states)

    def __call__(self, nets: StageNetworks) -> dict:
        name = self.stage.prefix
        gen = torch.Generator().manual_seed(self.seed)
        p, device = self.problem, nets_device(nets)
        if self.reference is not None:
            nodes = self.reference.grid.points()
            pred = self.predicted(nets, nodes)
            true = getattr(self.reference, self.stage.grid_set)
            iou = float((pred & true).sum() / (pred | true).sum().clamp(min=1))
            claimed = lambda x: self.predicted(nets, x)  # noqa: E731
            x0 = sample_where(p, claimed, self.n_states, gen, device, what=f"the learned {name.upper()} set")
            precision = float(self.outcome(nets, x0).float().mean()) if len(x0) else 0.0
            return {
                "score": iou * precision,
                f"{name}_iou_vs_grid": iou,
                f"{name}_precision": precision,
                f"{name}_volume": self.reference.grid.volume(pred),
            }
        if self.stage.kernel:
            x0 = sample_where(p, lambda x: p.target_margin(x) > 0, self.n_states, gen, what="T")
        else:
            x0 = p.sample(self.n_states, generator=gen)
        x0 = x0.to(device)
        outcome = self.outcome(nets, x0)
        pred = self.predicted(nets, x0)
        return {
            "score": net_verified_fraction(pred, outcome),
            f"{name}_balanced_accuracy": balanced_accuracy(pred, outcome),
            f"{name}_precision": float(outcome[pred].float().mean()) if pred.any() else 0.0,
            f"{name}_predicted_fraction": float(pred.float().mean()),
        }


# ----------------------------------------------------------------- the paper's claims
def rate(ok: torch.Tensor) -> float | None:
    """The share of True in ``ok`` (``None`` for an empty sample)."""
    return float(ok.float().mean()) if ok.numel() else None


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
    gradient: GradientSettings | None = None,
    best_response: BestResponseSettings | None = None,
    truth: Callable[[torch.Tensor], torch.Tensor] | None = None,
    plotted: int = 16,
    progress: bool = False,
    deadline: float | None = None,
) -> tuple[dict, dict]:
    """Claim 2 (accuracy of ``{V > 0}``) and Claim 3 (success of ``pi_RAS`` vs RA), PROBLEMS.md.

    The adversary is the learned stage-V disturbance policy (as the paper); the same figures
    under the other ``adversaries`` (:data:`~ras_torchrl.adversaries.ADVERSARIES`) get the
    adversary's name as suffix, e.g. ``ras_accuracy_gradient``, and under all of them together
    the suffix ``_strongest`` (a start succeeds only if it succeeds against every adversary run,
    the learned one included). ``pi_RAS`` and the RA policy meet each adversary under the same rule.

    ``deadline`` (a ``time.monotonic()`` value, ``budget.minutes``): no adversary starts after it
    (those skipped are listed in ``eval_skipped_adversaries`` and left out of ``_strongest``), and
    the gradient search stops there.

    ``truth`` (the exact RAS set, e.g. the grid's on 2-D problems) adds the validation figures:
    ``grid_overclaim_share`` (learned-RAS starts outside the true set), ``grid_overclaim_falsified*``
    (the share of those each adversary makes fail) and ``grid_inside_failure_rate*`` (starts in the
    true set that ``pi_RAS`` fails anyway).

    Returns ``(metrics, counterexamples)``: the failing starts inside the learned RAS set, per
    policy (``"ras"``, ``"ra"``) and adversary, as plain tensors (start ``x0 [K, n]``, the
    disturbance sequence ``[K, T, m_d]`` played, ``start`` index into the inside sample); under
    ``"strongest"`` also which adversary falsified it and, for the first ``plotted``, the states
    of its re-rolled trajectory.
    """
    gen = torch.Generator().manual_seed(seed)
    v = v_nets.value()
    in_ras = lambda x: v(x).squeeze(-1) > 0  # noqa: E731
    device = nets_device(v_nets)
    x_in = sample_where(problem, in_ras, n_inside, gen, device, what="the learned RAS set")
    x_out = sample_where(
        problem, lambda x: ~in_ras(x), n_outside, gen, device, what="the complement of the RAS set"
    )
    n_in, n_out = len(x_in), len(x_out)
    names = ("learned", *adversaries)
    out: dict = {
        "eval_steps": steps,
        "eval_n_inside": n_in,
        "eval_n_outside": n_out,
        "eval_adversaries": list(names),
    }
    pi_ras = SwitchingPolicy(problem, h_nets, v_nets, hg_threshold)
    arena = Arena(
        problem,
        steps,
        v_nets.disturbance_policy,
        switching_value(pi_ras, v),
        (v_nets.disturbance_policy, h_nets.disturbance_policy),
        worst_case_samples,
        gradient or GradientSettings(),
        best_response,
        gen,
        progress,
        deadline,
    )
    policies = {"ras": (pi_ras, torch.cat((x_in, x_out)))}
    if ra_nets is not None:
        policies["ra"] = (ra_nets.control_policy, x_in)
    attacks: dict = {key: {} for key in policies}
    summaries: dict = {}  # the strongest-of-all attack per policy
    seconds = dict.fromkeys(names, 0.0)
    for key, (control, x0) in policies.items():
        for name in names:
            if name != "learned" and deadline is not None and time.monotonic() > deadline:
                continue  # out of time (budget.minutes): skipped, for both policies below
            start = time.perf_counter()
            attacks[key][name] = arena.attack(
                name, control, x0, attacks[key].get("learned"), f"pi_{key.upper()}"
            )
            seconds[name] += time.perf_counter() - start
    skipped = [name for name in names if not all(name in attacks[key] for key in policies)]
    if skipped:
        log.warning("eval: out of its time budget, adversaries %s skipped", skipped)
        names = tuple(name for name in names if name not in skipped)
        attacks = {key: {name: attacks[key][name] for name in names} for key in policies}
        out.update(eval_adversaries=list(names), eval_skipped_adversaries=skipped)
    out.update({f"eval_seconds_{name}": seconds[name] for name in names})
    counterexamples = {"steps": steps, "adversaries": list(names)}
    pred = torch.arange(n_in + n_out, device=device) < n_in
    in_truth = None if truth is None else truth(policies["ras"][1]).to(device)
    if in_truth is not None:
        out["grid_overclaim_share"] = rate(~in_truth[:n_in])
    for key, (control, x0) in policies.items():
        summary, first = strongest(attacks[key], names)
        summaries[key] = summary
        for name, attack in (*attacks[key].items(), ("strongest", summary)):
            suffix = "" if name == "learned" else f"_{name}"
            ok = attack.success
            if key == "ras":
                out[f"ras_accuracy{suffix}"] = rate(ok == pred)
                out[f"ras_success_rate{suffix}"] = rate(ok[:n_in])
                out[f"ras_outside_failure_rate{suffix}"] = rate(~ok[n_in:])
                if in_truth is not None:
                    out[f"grid_overclaim_falsified{suffix}"] = rate(~ok[:n_in][~in_truth[:n_in]])
                    out[f"grid_inside_failure_rate{suffix}"] = rate(~ok[in_truth])
            else:
                out[f"ra_success_rate{suffix}"] = rate(ok)
                out[f"ra_reach_rate{suffix}"] = rate(attack.reached)
        counterexamples[key] = {
            name: failures(attack, x0[:n_in])
            for name, attack in (*attacks[key].items(), ("strongest", summary))
        }
        counterexamples[key]["strongest"]["adversary"] = first[:n_in][~summary.success[:n_in]].cpu()
        replay_counterexamples(problem, control, counterexamples[key]["strongest"], plotted, device)
        if (search := attacks[key].get("gradient")) is not None and search.history is not None:
            out[f"{key}_gradient_search_falsified"] = search.history  # starts falsified per step
            cap = (gradient or GradientSettings()).iterations
            out[f"{key}_gradient_search_capped"] = len(search.history) >= cap  # still finding failures?
    if "ra" in policies:
        per_adversary = {k: {**attacks[k], "strongest": summaries[k]} for k in policies}
        out.update(ra_succeeds_where_ras_fails(per_adversary, n_in))
    return out, counterexamples


def ra_succeeds_where_ras_fails(attacks: dict, n_in: int) -> dict:
    """Per adversary of ``attacks["ras"]`` and ``attacks["ra"]`` (``"strongest"`` among them), the
    inside starts from which the RA policy succeeds and ``pi_RAS`` fails: ``pi_RAS`` should never be
    worse than the baseline it refines (``ras_fails_where_ra_succeeds*``, counts); a warning names
    the strongest case."""
    out = {}
    for name in attacks["ras"]:
        ras, ra = attacks["ras"][name].success, attacks["ra"][name].success
        suffix = "" if name == "learned" else f"_{name}"
        out[f"ras_fails_where_ra_succeeds{suffix}"] = int((~ras[:n_in] & ra).sum())
    if worse := out["ras_fails_where_ra_succeeds_strongest"]:
        log.warning(
            "the RA policy succeeds from %d of the %d starts inside the learned RAS set where pi_RAS fails "
            "(under the strongest adversary): pi_RAS is worse than the baseline there",
            worse,
            n_in,
        )
    return out


def strongest(attacks: dict[str, Attack], names) -> tuple[Attack, torch.Tensor]:
    """All ``attacks`` at once: a start succeeds (or reaches T) only if it does against every one;
    the sequence kept is that of the first adversary in ``names`` that falsified it, whose index
    is returned too (0 where none did)."""
    success = torch.stack([attacks[n].success for n in names])  # [A, B]
    first = (~success).float().argmax(0)
    sequences = torch.stack([attacks[n].disturbances for n in names])  # [A, T, B, m]
    b = torch.arange(success.shape[1], device=success.device)
    reached = torch.stack([attacks[n].reached for n in names]).all(0)
    return Attack(success.all(0), reached, sequences[first, :, b].transpose(0, 1)), first


def failures(attack: Attack, x0: torch.Tensor) -> dict:
    """The starts of ``x0`` (the first ``len(x0)`` of the attack) that it made fail, as plain tensors."""
    fail = ~attack.success[: len(x0)]
    return {
        "x0": x0[fail].cpu(),
        "disturbances": attack.disturbances[:, : len(x0)][:, fail].transpose(0, 1).cpu(),
        "start": fail.nonzero().squeeze(1).cpu(),
    }


def replay_counterexamples(problem: Problem, control, found: dict, plotted: int, device) -> None:
    """Re-roll the first ``plotted`` counterexamples of ``found`` (:func:`failures`) with their exact
    disturbance sequences; adds their ``states [k, T+1, n]`` and whether each fails again."""
    x0, d = found["x0"][:plotted].to(device), found["disturbances"][:plotted].transpose(0, 1).to(device)
    states = rollout(problem, x0, control, OpenLoop(d), d.shape[0])
    found["states"] = states.transpose(0, 1).cpu()
    found["verified"] = ~ras_task_success(problem, states).cpu()
