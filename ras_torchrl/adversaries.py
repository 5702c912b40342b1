"""Adversaries of the evaluation (PROBLEMS.md, evaluation protocols: the learned disturbance is
weak, a robust claim also needs stronger ones). Each meets ``pi_RAS`` and the RA policy under
the same rule; :meth:`Arena.attack` returns what the rollout did (:class:`Attack`).

- ``learned``: the stage-V disturbance policy (the paper's protocol; always run).
- ``bang_bang``: a random vertex of the disturbance box at every step.
- ``worst_case``: one step of lookahead: the sampled disturbance that minimises the learned value
  of the next state.
- ``best_response``: the control frozen, a fresh disturbance trained against it with the
  project's max-min loss, on the RAS task's own two stages (:func:`train_best_response`).
- ``gradient``: falsification by an open-loop disturbance sequence per start, optimised through
  the differentiable dynamics and closed loop (:func:`gradient_falsify`).

Every failure an adversary reports comes from a rollout with :func:`~ras_torchrl.rollout.rollout`
of the disturbance sequence it played, stored in the :class:`Attack`: a real counterexample.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable

import torch
from tensordict.nn import TensorDictModule
from torch import nn

from envs import Problem

from .data import make_collector, make_env, make_exploration_policy, make_replay_buffer, transitions
from .learner import Learner, make_optimizers, stage_gamma
from .loss import MaxMinDDPGLoss
from .networks import CONTROL_ACTION, CONTROL_OBS, make_critic, make_disturbance_actor
from .progress import bar as progress_bar
from .rollout import ras_task_success, reached_target, rollout
from .targets import TargetRule, transform_hg

log = logging.getLogger(__name__)
Policy = Callable[[torch.Tensor], torch.Tensor]

#: adversaries of ``eval.adversaries``, run besides the learned stage-V disturbance
ADVERSARIES = ("bang_bang", "worst_case", "best_response", "gradient")


def check_adversaries(names, key: str = "adversaries") -> None:
    """A ``ValueError`` naming the entries of ``names`` that are not in :data:`ADVERSARIES`."""
    unknown = set(names) - set(ADVERSARIES)
    if unknown:
        raise ValueError(f"unknown {key} {sorted(unknown)}; valid: {', '.join(ADVERSARIES)}")


# ----------------------------------------------------------------- playing a disturbance
@dataclasses.dataclass
class Attack:
    """What one adversary did to one control policy from starts ``x0 [B, n]``."""

    success: torch.Tensor  #: ``[B]``: the RAS task done (PROBLEMS.md)
    reached: torch.Tensor  #: ``[B]``: the RA task done (T reached, safe until then)
    disturbances: torch.Tensor  #: ``[T, B, m_d]``: the sequence played (replay with :class:`OpenLoop`)
    #: a search's starts falsified after each of its steps (``gradient``), else ``None``
    history: list[int] | None = None


class OpenLoop:
    """A disturbance sequence ``[T, B, m_d]`` played one step per call (for ``rollout``)."""

    def __init__(self, sequence: torch.Tensor):
        self.sequence, self.t = sequence, 0

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        d = self.sequence[self.t]
        self.t += 1
        return d.to(x)


def play(
    problem: Problem,
    x0: torch.Tensor,
    control: Policy,
    disturbance: Policy,
    steps: int,
    desc: str = "",
    progress=False,
) -> Attack:
    """Roll ``control`` out against ``disturbance`` (a closed-loop policy or an :class:`OpenLoop`),
    recording the disturbance played (clipped to the box, as the dynamics do)."""
    played = []
    bar = progress_bar(progress, total=steps, desc=desc, leave=False)

    def recorded(x):
        d = problem.clip_disturbance(disturbance(x))
        played.append(d)
        bar.update()
        return d

    try:
        states = rollout(problem, x0, control, recorded, steps)
    finally:
        bar.close()
    d = torch.stack(played) if played else x0.new_zeros(0, len(x0), problem.disturbance_dim)
    return Attack(ras_task_success(problem, states), reached_target(problem, states), d)


# ----------------------------------------------------------------- one-step adversaries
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


def switching_value(pi_ras, v_value: Callable) -> Callable[[torch.Tensor, torch.Tensor], torch.Tensor]:
    """``value(x, x_next)`` for :func:`sampled_worst_case`: the value ``pi_RAS`` follows from ``x``,
    H where ``x`` is in the learned kernel, else V (each network only at the states that use it)."""

    def value(x: torch.Tensor, x_next: torch.Tensor) -> torch.Tensor:
        in_kernel = pi_ras.hg(x) > 0
        out = x_next.new_empty(x_next.shape[:-1])
        out[:, in_kernel] = pi_ras.h_value(x_next[:, in_kernel]).squeeze(-1)
        out[:, ~in_kernel] = v_value(x_next[:, ~in_kernel]).squeeze(-1)
        return out

    return value


# ----------------------------------------------------------------- best response
@dataclasses.dataclass(frozen=True)
class BestResponseSettings:
    """``eval.best_response``, with what it reuses from the run: the ``algo`` node (networks,
    optimiser, collector, stage H and V settings) and the run's kernel threshold."""

    algo: object
    updates: int = 1000  #: gradient updates per stage (H, then V)
    hg_threshold: float = 0.0
    seed: int = 0
    batch_size: int | None = 256  #: ``None``: the stage's ``algo.stages.<S>.batch_size``


class FrozenControl(nn.Module):
    """A fixed control policy as a module without parameters: the max-min loss neither trains it
    nor keeps a target copy of it."""

    def __init__(self, policy: Policy):
        super().__init__()
        self._policy = (policy,)  # in a tuple, an nn.Module policy is not registered as a child

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            return self._policy[0](x)


def _fit_disturbance(
    problem, control_module, stage: str, rule: TargetRule, s: BestResponseSettings, device, bar
):
    """Train a fresh disturbance actor and value critic of ``stage`` against the frozen control:
    :class:`MaxMinDDPGLoss`, the data pipeline and :meth:`Learner.update` of the training stages,
    the control left out of the optimisers. Returns ``(actor, critic)`` modules."""
    algo, st = s.algo, s.algo.stages[stage]
    net, col = algo.network, algo.collector
    torch.manual_seed(s.seed)
    actor = make_disturbance_actor(problem, net.actor_hidden, net.activation).to(device)
    critic = make_critic(problem, "value", net.critic_hidden, net.activation, rule.initial_bound(problem))
    critic = critic.to(device)
    loss = MaxMinDDPGLoss(control_module, actor, critic, rule, problem, "value", stage_gamma(algo, stage))
    loss = loss.to(device)
    # torch's default Adam, as the best response has always had (fused Adam rounds differently)
    optimizers = make_optimizers(algo.optim, fused=False, critic=critic, disturbance=actor)
    learner = Learner(loss, optimizers, st.tau, algo.optim, name=f"best response, stage {stage}")
    env = make_env(problem, col.num_envs, st.episode_steps, st.target_fraction, device, s.seed)
    policy = make_exploration_policy(env, control_module, actor, col.sigma)
    collector = make_collector(env, policy, col.frames_per_batch, col.init_random_frames, device)
    buffer = make_replay_buffer(algo.replay_buffer.size, s.batch_size or st.batch_size, device)
    updates = 0
    try:
        for data in collector:
            buffer.extend(transitions(data, rule.h_value))
            if len(buffer) < col.init_random_frames:
                continue
            for _ in range(int(col.updates_per_batch)):
                learner.update(buffer.sample().to(device), updates)
                updates += 1
                bar.update()
                if updates >= s.updates:
                    return actor.eval().requires_grad_(False), critic.eval().requires_grad_(False)
    finally:
        collector.shutdown()


def train_best_response(
    problem: Problem, control: Policy, settings: BestResponseSettings, device="cpu", desc="", progress=False
) -> Policy:
    """A disturbance trained against the frozen ``control`` on the RAS task's own two stages, the
    control fixed: first the stage-H rule (stay in T ∩ C; its critic gives this control's kernel
    ``H_g``), then the stage-V rule (reach that kernel safely). The policy it returns plays the
    stage-H actor inside that kernel (``H_g > 0``, same threshold as the run) and the stage-V actor
    elsewhere, as ``pi_RAS`` switches. Value critics (targets through the known dynamics)."""
    module = TensorDictModule(FrozenControl(control), in_keys=[CONTROL_OBS], out_keys=[CONTROL_ACTION])
    bar = progress_bar(progress, total=2 * settings.updates, desc=desc, leave=False)
    try:
        h_actor, h_critic = _fit_disturbance(problem, module, "H", TargetRule("H"), settings, device, bar)
        h_value = h_critic.module
        rule = TargetRule(
            "V", h_value, settings.hg_threshold, settings.algo.reach_margin_form, settings.algo.reach_scale
        )
        v_actor, _ = _fit_disturbance(problem, module, "V", rule, settings, device, bar)
    finally:
        bar.close()

    def policy(x: torch.Tensor) -> torch.Tensor:
        hg = transform_hg(h_value(x).squeeze(-1), problem.target_margin(x), settings.hg_threshold)
        return torch.where((hg > 0).unsqueeze(-1), h_actor.module(x), v_actor.module(x))

    return policy


# ----------------------------------------------------------------- gradient falsification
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
    b, m = len(x0), problem.disturbance_dim
    horizon = min(s.horizon or steps, steps)
    low, high = problem.disturbance_low.to(x0), problem.disturbance_high.to(x0)
    mid, half = (high + low) / 2, (high - low) / 2
    seqs = restart_sequences(
        problem, b, steps, s.restarts, generator, None if first is None else first.disturbances
    )
    seqs = seqs.to(device)
    z = ((seqs[:, :horizon] - mid) / half).clamp(-1, 1).requires_grad_()  # [R, K, B, m]
    adam = torch.optim.Adam([z], lr=s.lr)
    best_restart = torch.zeros(b, dtype=torch.long, device=device)
    best_head = seqs[0, :horizon].clone()  # [K, B, m]: restart 0 exactly, until the search beats it
    best_rob = torch.full((b,), torch.inf, device=device)
    failed = torch.zeros(b, dtype=torch.bool, device=device) if first is None else ~first.success
    chunk_size = max(1, s.batch // s.restarts)
    history: list[int] = []
    stopped = f"cap of {s.iterations} reached"  #: why the search ended, for the log
    bar = progress_bar(progress, total=s.iterations, desc=desc, leave=False)
    for _ in range(s.iterations):
        active = (~failed).nonzero().squeeze(1)
        if not len(active):
            stopped = "every start falsified"
            break
        adam.zero_grad(set_to_none=True)
        for idx in active.split(chunk_size):
            zc = z[:, :, idx]  # [R, K, c, m]
            r, c = zc.shape[0], len(idx)
            d = (mid + half * zc).transpose(0, 1).reshape(horizon, r * c, m)
            rob, fail = _window_robustness(problem, control, x0[idx].repeat(r, 1), d, s, steps)
            rob[torch.isfinite(rob)].sum().backward()
            with torch.no_grad():
                score = torch.where(fail.view(r, c), -torch.inf, rob.detach().view(r, c))
                low_rob, which = score.min(0)
                better = low_rob < best_rob[idx]
                best_rob[idx] = torch.where(better, low_rob, best_rob[idx])
                best_restart[idx] = torch.where(better, which, best_restart[idx])
                head = d.detach().view(horizon, r, c, m)[:, which, torch.arange(c, device=device)]
                best_head[:, idx] = torch.where(better[:, None], head, best_head[:, idx])
                failed[idx] |= fail.view(r, c).any(0)
        history.append(int(failed.sum()))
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
    sequence = seqs[best_restart, :, torch.arange(b, device=device)].transpose(0, 1).clone()  # [T, B, m]
    sequence[:horizon] = best_head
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


# ----------------------------------------------------------------- the arena
@dataclasses.dataclass
class Arena:
    """The adversaries of one evaluation, ready to attack any control policy.

    Args:
        problem, steps: the game and the protocol's horizon.
        learned: the learned stage-V disturbance policy.
        worst_case_value: ``value(x, x_next)`` for ``worst_case`` (:func:`switching_value`).
        worst_case_candidates: learned disturbance policies among its candidates.
        worst_case_samples: its uniform draws per step.
        gradient, best_response: their settings (``best_response`` needed only if it is run).
        generator: all the adversaries' randomness.
        deadline: a ``time.monotonic()`` value at which the gradient search stops (``budget.minutes``).
    """

    problem: Problem
    steps: int
    learned: Policy
    worst_case_value: Callable | None = None
    worst_case_candidates: tuple = ()
    worst_case_samples: int = 4
    gradient: GradientSettings = dataclasses.field(default_factory=GradientSettings)
    best_response: BestResponseSettings | None = None
    generator: torch.Generator = dataclasses.field(default_factory=lambda: torch.Generator().manual_seed(0))
    progress: bool = False
    deadline: float | None = None

    def attack(
        self, name: str, control: Policy, x0: torch.Tensor, learned: Attack | None = None, label=""
    ) -> Attack:
        """Adversary ``name`` (``"learned"`` or one of :data:`ADVERSARIES`) against ``control`` from
        ``x0``; ``gradient`` restarts from the ``learned`` attack when given."""
        p, desc = self.problem, f"{label} vs {name}"
        if not len(x0):  # e.g. an empty learned RAS set: nothing to attack, nothing to train
            none = torch.zeros(0, dtype=torch.bool, device=x0.device)
            return Attack(none, none, x0.new_zeros(self.steps, 0, p.disturbance_dim))
        if name == "gradient":
            with torch.enable_grad():
                return gradient_falsify(
                    p,
                    control,
                    x0,
                    self.steps,
                    self.gradient,
                    self.generator,
                    learned,
                    desc,
                    self.progress,
                    self.deadline,
                )
        if name == "learned":
            disturbance = self.learned
        elif name == "bang_bang":
            disturbance = bang_bang(p, self.generator)
        elif name == "worst_case":
            disturbance = sampled_worst_case(
                p,
                control,
                self.worst_case_value,
                list(self.worst_case_candidates),
                self.generator,
                self.worst_case_samples,
            )
        elif name == "best_response":
            if self.best_response is None:
                raise ValueError("the best_response adversary needs BestResponseSettings")
            with torch.enable_grad():
                disturbance = train_best_response(
                    p, control, self.best_response, x0.device, f"{desc} (training)", self.progress
                )
        else:
            raise ValueError(f"unknown adversary {name!r}; valid: learned, {', '.join(ADVERSARIES)}")
        return play(p, x0, control, disturbance, self.steps, desc, self.progress)
