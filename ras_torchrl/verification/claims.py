"""The paper's claims for a trained run (paper Sec. V-C, PROBLEMS.md protocols).

:func:`evaluate_claims`: Claim 2 (set accuracy of ``{V > 0}``) and Claim 3 (RAS success of
``pi_RAS`` vs the RA policy), under the learned disturbance, under the stronger adversaries of
:mod:`ras_torchrl.verification.arena`, and under all of them at once (:func:`strongest`); with
the exact RAS set (the grid's, 2-D), which of the learned set's overclaims each adversary catches.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

import torch

from envs import Problem

from ..data import sample_where
from ..networks import StageNetworks
from ..policy import SwitchingPolicy
from ..rollout import ras_task_success, rollout
from .arena import Arena
from .attack import Attack, OpenLoop, switching_value
from .best_response import BestResponseSettings
from .falsifier import GradientSettings
from .set_quality import nets_device

log = logging.getLogger(__name__)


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
    under the other ``adversaries`` (:data:`~ras_torchrl.verification.arena.ADVERSARIES`) get the
    adversary's name as suffix, e.g. ``ras_accuracy_gradient``, and under all of them together
    the suffix ``_strongest`` (a start succeeds only if it succeeds against every adversary run,
    the learned one included). ``pi_RAS`` and the RA policy meet each adversary under the same rule.

    ``deadline`` (a ``time.monotonic()`` value, ``budget.minutes``): no adversary starts after it
    (those skipped are listed in ``eval_skipped_adversaries`` and left out of ``_strongest``), and
    the gradient search stops there.

    ``truth`` (the exact RAS set, e.g. the grid's on 2-D problems) adds the validation figures:
    ``grid_overclaim_share`` (learned-RAS starts outside the true set), ``grid_overclaim_falsified*``
    (the share of those each adversary makes fail), ``grid_inside_failure_rate*`` (starts in the
    true set that ``pi_RAS`` fails anyway), ``grid_missed_share`` (outside starts inside the true
    set: what the learned set misses) and ``grid_outside_success*`` (outside starts outside the
    true set too, from which ``pi_RAS`` succeeds: accuracy errors that the exact set would make as
    well, because the adversary is weaker there than the worst case).

    Returns ``(metrics, counterexamples)``: the failing starts inside the learned RAS set, per
    policy (``"ras"``, ``"ra"``) and adversary, as plain tensors (start ``x0 [K, n]``, the
    disturbance sequence ``[K, T, m_d]`` played, ``start`` index into the inside sample); under
    ``"strongest"`` also which adversary falsified it and, for the first ``plotted``, the states
    of its re-rolled trajectory.
    """
    gen = torch.Generator().manual_seed(seed)
    v = v_nets.value()
    x_in, x_out = claim_starts(problem, v, n_inside, n_outside, gen, nets_device(v_nets))
    n_in = len(x_in)
    names = ("learned", *adversaries)
    out: dict = {"eval_steps": steps, "eval_n_inside": n_in, "eval_n_outside": len(x_out)}
    out["eval_adversaries"] = list(names)
    pi_ras = SwitchingPolicy(problem, h_nets, v_nets, hg_threshold)
    gradient = gradient or GradientSettings()
    arena = Arena(
        problem,
        steps,
        v_nets.disturbance_policy,
        worst_case_value=switching_value(pi_ras, v),
        worst_case_candidates=(v_nets.disturbance_policy, h_nets.disturbance_policy),
        worst_case_samples=worst_case_samples,
        gradient=gradient,
        best_response=best_response,
        generator=gen,
        progress=progress,
        deadline=deadline,
    )
    policies = {"ras": (pi_ras, torch.cat((x_in, x_out)))}
    if ra_nets is not None:
        policies["ra"] = (ra_nets.control_policy, x_in)
    attacks, names = run_attacks(arena, policies, names, deadline, out)
    counterexamples = {"steps": steps, "adversaries": list(names)}
    in_truth = None if truth is None else truth(policies["ras"][1]).to(x_in.device)
    if in_truth is not None:
        out["grid_overclaim_share"] = rate(~in_truth[:n_in])
        out["grid_missed_share"] = rate(in_truth[n_in:])
    for key, (control, x0) in policies.items():
        summary, first = strongest(attacks[key], names)
        attacks[key]["strongest"] = summary
        out.update(policy_metrics(key, attacks[key], n_in, in_truth))
        counterexamples[key] = {name: failures(attack, x0[:n_in]) for name, attack in attacks[key].items()}
        counterexamples[key]["strongest"]["adversary"] = first[:n_in][~summary.success[:n_in]].cpu()
        replay_counterexamples(problem, control, counterexamples[key]["strongest"], plotted, x_in.device)
        if (search := attacks[key].get("gradient")) is not None and search.history is not None:
            out[f"{key}_gradient_search_falsified"] = search.history  # starts falsified per step
            capped = len(search.history) >= gradient.iterations  # still finding failures?
            out[f"{key}_gradient_search_capped"] = capped
    if "ra" in policies:
        out.update(ra_succeeds_where_ras_fails(attacks, n_in))
    return out, counterexamples


def claim_starts(problem: Problem, v, n_inside: int, n_outside: int, gen, device):
    """The protocol's starts: ``n_inside`` drawn inside the learned RAS set ``{V > 0}``, then
    ``n_outside`` outside it."""
    in_ras = lambda x: v(x).squeeze(-1) > 0  # noqa: E731
    x_in = sample_where(problem, in_ras, n_inside, gen, device, what="the learned RAS set")
    x_out = sample_where(
        problem, lambda x: ~in_ras(x), n_outside, gen, device, what="the complement of the RAS set"
    )
    return x_in, x_out


def run_attacks(arena: Arena, policies: dict, names: tuple, deadline: float | None, out: dict):
    """Every adversary of ``names`` against every policy of ``policies`` (``key: (control, x0)``),
    the learned one first (the gradient search restarts from it). Past ``deadline`` no adversary
    starts; those skipped for some policy are dropped for all and listed in ``out``, which also
    gets each adversary's seconds. Returns ``({key: {name: Attack}}, the names kept)``."""
    attacks: dict = {key: {} for key in policies}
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
    return attacks, names


def policy_metrics(key: str, attacks: dict[str, Attack], n_in: int, in_truth: torch.Tensor | None) -> dict:
    """The figures of one policy (``"ras"``: ``pi_RAS`` from the inside then the outside starts;
    ``"ra"``: the RA policy from the inside ones) under each adversary, suffixed by its name."""
    out = {}
    for name, attack in attacks.items():
        suffix = "" if name == "learned" else f"_{name}"
        ok = attack.success
        if key == "ras":
            pred = torch.arange(len(ok), device=ok.device) < n_in
            out[f"ras_accuracy{suffix}"] = rate(ok == pred)
            out[f"ras_success_rate{suffix}"] = rate(ok[:n_in])
            out[f"ras_outside_failure_rate{suffix}"] = rate(~ok[n_in:])
            if in_truth is not None:
                out[f"grid_overclaim_falsified{suffix}"] = rate(~ok[:n_in][~in_truth[:n_in]])
                out[f"grid_inside_failure_rate{suffix}"] = rate(~ok[in_truth])
                out[f"grid_outside_success{suffix}"] = rate(ok[n_in:][~in_truth[n_in:]])
        else:
            out[f"ra_success_rate{suffix}"] = rate(ok)
            out[f"ra_reach_rate{suffix}"] = rate(attack.reached)
    return out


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
