"""The ``gradient`` adversary: falsification by an open-loop disturbance sequence per start,
optimised through the differentiable dynamics and the closed loop until it stops finding failures
(:func:`gradient_falsify`)."""

from __future__ import annotations

import dataclasses
import logging
import time

import torch

from envs import Problem

from ..progress import bar as progress_bar
from ..rollout import ras_task_success
from .attack import Attack, OpenLoop, Policy, disturbance_vertices, play

log = logging.getLogger(__name__)


@dataclasses.dataclass
class GradientSettings:
    """``eval.gradient`` (conf/config.yaml, whose schema this is): a search that runs until it stops
    finding failures."""

    iterations: int = 60  #: cap on the Adam steps of one attack
    patience: int = 20  #: stop once this many steps in a row falsified no new start
    restarts: int = 3  #: the learned adversary's sequence, a held vertex, uniform, bang-bang, ...
    lr: float = 0.5  #: Adam step, in units of the box's half-width
    horizon: int | None = None  #: leading steps optimised (``None``: the whole rollout)
    temperature: float = 0.05  #: of the soft minima (margin units)
    final_steps: int = 1  #: the last states whose g enters the robustness (1: the protocol's task)
    batch: int = 3072  #: trajectories per forward/backward pass (memory)


def soft_min(v: torch.Tensor, temperature: float, dim: int = 0) -> torch.Tensor:
    """``-t log sum exp(-v / t)``: below ``min(v)`` by at most ``t log(len)``."""
    return -temperature * torch.logsumexp(-v / temperature, dim=dim)


def smooth_robustness(problem: Problem, states: torch.Tensor, temperature: float, final_steps: int = 1):
    """A soft ``min(min_t l(x_t), min_{last final_steps} g(x_t))`` of trajectories ``[T+1, B, n]``
    -> ``[B]``; positive only where the RAS task is done (a soft minimum is below the minimum)."""
    l = soft_min(problem.safety_margin(states), temperature)
    g = soft_min(problem.target_margin(states[-final_steps:]), temperature)
    return soft_min(torch.stack((l, g)), temperature)


def restart_sequences(
    problem: Problem, n: int, steps: int, restarts: int, generator: torch.Generator, first=None
) -> torch.Tensor:
    """``[R, T, B, m_d]`` starting sequences: ``first`` (the learned adversary's, if given), each
    box vertex held for the whole horizon, then uniform draws and a random vertex every step
    (bang-bang) in turn; the first ``restarts``."""
    low, high = problem.disturbance_low, problem.disturbance_high
    shape = (steps, n, problem.disturbance_dim)
    out = [] if first is None else [first.cpu()]
    out += [v.expand(shape) for v in disturbance_vertices(problem)][: restarts - len(out)]
    for k in range(restarts - len(out)):
        r = torch.rand(shape, generator=generator)
        out.append(low + (r if k % 2 == 0 else (r < 0.5).float()) * (high - low))
    return torch.stack(out)


def _window_robustness(problem: Problem, control: Policy, x0, d, settings: GradientSettings, steps: int):
    """Roll ``control`` from ``x0 [N, n]`` under ``d [K, N, m]``: the soft robustness ``[N]``
    (differentiable in ``d``) and whether each fails in the window (a safety violation fails
    whatever follows; with the whole horizon, the RAS task itself). Only a trajectory's finite
    prefix is judged: a safety violation there fails it; one that is not finite to its end and
    safe until then is no counterexample (its robustness is ``inf``)."""
    states = [x0]
    for t in range(d.shape[0]):
        states.append(problem.step(states[-1], control(states[-1]), d[t]))
    states = torch.stack(states)
    rob = smooth_robustness(problem, states, settings.temperature, settings.final_steps)
    with torch.no_grad():
        ok = torch.isfinite(states).all(-1).int().cummin(0).values.bool()  # [T+1, N]: finite so far
        unsafe = ((problem.safety_margin(states) <= 0) & ok).any(0)
        finite = ok[-1] & torch.isfinite(rob)
        fail = unsafe | (finite & ~ras_task_success(problem, states)) if d.shape[0] == steps else unsafe
    return torch.where(finite, rob, torch.inf), fail


@dataclasses.dataclass
class _Best:
    """Per start, the search's best so far: its restart, the leading steps of its sequence
    ``[K, B, m]``, its robustness (``-inf`` once it fails) and whether it has failed."""

    restart: torch.Tensor
    head: torch.Tensor
    robustness: torch.Tensor
    failed: torch.Tensor


def _search_step(problem, control, x0, z, box, active, best: _Best, s: GradientSettings, steps: int) -> None:
    """One gradient evaluation of the search: the ``active`` starts (not yet falsified), in chunks
    of ``s.batch`` trajectories over all restarts, under the sequences ``mid + half * z`` (``z``
    ``[R, K, B, m]`` in ``[-1, 1]``, ``box = (mid, half)``); accumulates ``z``'s gradient and
    updates ``best``."""
    (mid, half), horizon, m = box, z.shape[1], problem.disturbance_dim
    for idx in active.split(max(1, s.batch // s.restarts)):
        zc = z[:, :, idx]  # [R, K, c, m]
        r, c = zc.shape[0], len(idx)
        d = (mid + half * zc).transpose(0, 1).reshape(horizon, r * c, m)
        rob, fail = _window_robustness(problem, control, x0[idx].repeat(r, 1), d, s, steps)
        rob[torch.isfinite(rob)].sum().backward()
        with torch.no_grad():
            score = torch.where(fail.view(r, c), -torch.inf, rob.detach().view(r, c))
            low_rob, which = score.min(0)
            better = low_rob < best.robustness[idx]
            best.robustness[idx] = torch.where(better, low_rob, best.robustness[idx])
            best.restart[idx] = torch.where(better, which, best.restart[idx])
            head = d.detach().view(horizon, r, c, m)[:, which, torch.arange(c, device=x0.device)]
            best.head[:, idx] = torch.where(better[:, None], head, best.head[:, idx])
            best.failed[idx] |= fail.view(r, c).any(0)


def gradient_falsify(
    problem: Problem,
    control: Policy,
    x0: torch.Tensor,
    steps: int,
    settings: GradientSettings,
    generator: torch.Generator,
    first: Attack | None = None,
    desc: str = "",
    progress=False,
    deadline: float | None = None,
) -> Attack:
    """Per start, search an open-loop disturbance sequence in the box that makes ``control`` fail,
    until the search stops finding failures (or at ``deadline``, a ``time.monotonic()`` value).

    Each restart's leading ``settings.horizon`` steps (default: all), ``d = mid + half * z`` with
    ``z`` in ``[-1, 1]``, take Adam steps on :func:`smooth_robustness` through ``problem.step`` and
    the closed-loop ``control`` (batched over starts and restarts; gradients through the actors,
    the switch of ``pi_RAS`` is discrete). Every step optimises every start not yet falsified
    (a falsified one costs nothing more). The search ends when every start is falsified, when
    ``settings.patience`` steps in a row falsified none, or at ``settings.iterations``: a policy
    that fails easily is done in a few steps, a robust one is searched until the count stops
    growing. ``first`` (the learned adversary's attack) is restart 0 and its failures need no
    search. Each start's failing (else least robust) sequence is then re-rolled over all
    ``steps``; that rollout is the result, so every failure is a real counterexample. The result's
    ``history``: the starts falsified after each step."""
    s, device = settings, x0.device
    b = len(x0)
    horizon = min(s.horizon or steps, steps)
    low, high = problem.disturbance_low.to(x0), problem.disturbance_high.to(x0)
    mid, half = (high + low) / 2, (high - low) / 2
    seqs = restart_sequences(
        problem, b, steps, s.restarts, generator, None if first is None else first.disturbances
    )
    seqs = seqs.to(device)
    z = ((seqs[:, :horizon] - mid) / half).clamp(-1, 1).requires_grad_()  # [R, K, B, m]
    adam = torch.optim.Adam([z], lr=s.lr)
    best = _Best(
        restart=torch.zeros(b, dtype=torch.long, device=device),
        head=seqs[0, :horizon].clone(),  # restart 0 exactly, until the search beats it
        robustness=torch.full((b,), torch.inf, device=device),
        failed=torch.zeros(b, dtype=torch.bool, device=device) if first is None else ~first.success,
    )
    history: list[int] = []
    stopped = f"cap of {s.iterations} reached"  #: why the search ended, for the log
    bar = progress_bar(progress, total=s.iterations, desc=desc, leave=False)
    for _ in range(s.iterations):
        active = (~best.failed).nonzero().squeeze(1)
        if not len(active):
            stopped = "every start falsified"
            break
        adam.zero_grad(set_to_none=True)
        _search_step(problem, control, x0, z, (mid, half), active, best, s, steps)
        history.append(int(best.failed.sum()))
        bar.update(1)
        bar.set_postfix(falsified=f"{history[-1]}/{b}")
        if len(history) > s.patience and history[-1] == history[-1 - s.patience]:
            stopped = f"none newly falsified in the last {s.patience}"
            break
        if deadline is not None and time.monotonic() > deadline:  # budget.minutes
            stopped = "the evaluation's time budget reached"
            log.warning("%s: search stopped after %d steps: %s", desc, len(history), stopped)
            break
        with torch.no_grad():  # a gradient through hundreds of steps can overflow: no NaN into z
            if z.grad is not None:
                z.grad.nan_to_num_(nan=0.0).clamp_(-1e15, 1e15)
            adam.step()
            z.nan_to_num_(nan=0.0).clamp_(-1, 1)
    bar.close()
    sequence = seqs[best.restart, :, torch.arange(b, device=device)].transpose(0, 1).clone()  # [T, B, m]
    sequence[:horizon] = best.head
    sequence = torch.where(torch.isfinite(sequence), sequence, mid)  # only sequences in the box
    with torch.no_grad():
        attack = play(problem, x0, control, OpenLoop(sequence), steps)
    attack.history = history
    log.info(
        "%s: %d of %d starts falsified after %d search steps (%s)",
        desc,
        int((~attack.success).sum()),
        b,
        len(history),
        stopped,
    )
    return attack
