"""Data side of a stage: batched env, exploring policy, TorchRL collector and replay buffer.

The collector steps ``num_envs`` games at once with the exploring policy

    u = clip(pi_u(x) + sigma w_u eps_u),   d = clip(pi_d(x) + sigma w_d eps_d),   x' = f(x, u, d)

(``w``: each box's half-width, ``eps ~ N(0, I)``; uniform actions for the first
``init_random_frames``), resets an env after ``episode_steps`` steps to a start drawn by
:class:`TargetMixSampler`, and the replay buffer holds the last ``size`` transitions
(:func:`transitions`), sampled uniformly.
"""

from __future__ import annotations

import logging

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.modules import AdditiveGaussianModule

from envs import Problem
from envs.torchrl_env import RASTorchRLEnv

log = logging.getLogger(__name__)

#: what the loss reads from a transition; everything else the collector returns is dropped
TRANSITION_KEYS = (
    ("control", "observation"),
    ("control", "action"),
    ("disturbance", "action"),
    ("control", "info", "target_margin"),
    ("control", "info", "safety_margin"),
    ("next", "control", "observation"),
)
#: stage V: the frozen stage-H value ``H(x)`` of each stored state, labelled once when it enters the
#: buffer (:func:`transitions`), so the loss does not run the stage-H network on every sample
H_VALUE = ("control", "info", "h_value")


class TargetMixSampler:
    """Reset distribution: a fraction of starts drawn uniformly inside the target T
    (by rejection from the sampling box, :func:`sample_where`), the rest uniformly over the box.

    Stage H learns a set inside T, so it needs data there; the box is what every stage covers.
    """

    def __init__(self, target_fraction: float):
        self.target_fraction = float(target_fraction)

    def __call__(self, problem: Problem, n: int, generator: torch.Generator) -> torch.Tensor:
        x = problem.sample(n, generator=generator, device=generator.device)
        n_target = int(round(self.target_fraction * n))
        if n_target:  # if T is too small to find them all, the rest stay uniform over the box
            inside = sample_where(
                problem, lambda y: problem.target_margin(y) > 0, n_target, generator, what="T"
            )
            x[: len(inside)] = inside
        return x


def sample_where(
    problem: Problem,
    predicate,
    n: int,
    generator: torch.Generator,
    device=None,
    max_draws: int = 1_000_000,
    what: str = "the requested set",
) -> torch.Tensor:
    """Up to ``n`` states uniform over ``{predicate(x)} ∩ box`` by batched rejection sampling
    (``predicate`` sees the draws on ``device``, by default the generator's device).

    Failure behaviour (the only one): if ``max_draws`` uniform draws find fewer than ``n`` states,
    it logs a warning naming ``what`` and returns the states it found (possibly none); callers
    that need exactly ``n`` fill the rest themselves."""
    device = device or generator.device
    found, count, drawn = [], 0, 0
    while count < n and drawn < max_draws:
        x = problem.sample(max(4 * n, 4096), generator=generator).to(device)
        drawn += len(x)
        x = x[predicate(x)]
        found.append(x)
        count += len(x)
    x = torch.cat(found)[:n] if found else problem.sample(0, generator=generator).to(device)
    if len(x) < n:
        log.warning("%s: found %d of %d states in %s (%d draws)", problem.name, len(x), n, what, drawn)
    return x


class ResumableEnv(RASTorchRLEnv):
    """:class:`RASTorchRLEnv` whose in-flight states can be saved and restored (``train.exact_resume``).

    The env is stateless: what a collector steps next is the tensordict the env handed out last
    (the second output of ``step_and_maybe_reset``: every env's state, margins and step count,
    mid-episode, with fresh starts where an episode ended). :meth:`in_flight` gives it as plain
    data; after :meth:`resume`, the next reset (the one a new collector does first) gives it back.
    """

    _last: TensorDictBase | None = None
    _resume: dict | None = None

    def step_and_maybe_reset(self, tensordict: TensorDictBase) -> tuple[TensorDictBase, TensorDictBase]:
        out, self._last = super().step_and_maybe_reset(tensordict)
        return out, self._last

    def in_flight(self) -> dict | None:
        """The states the next step starts from (``None`` before the first step)."""
        return None if self._last is None else self._last.exclude("collector").to_dict()

    def resume(self, in_flight: dict) -> None:
        """Make the next reset return ``in_flight`` (:meth:`in_flight` of an earlier env)."""
        self._resume = {k: v for k, v in in_flight.items() if k != "collector"}

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        if self._resume is None:
            return super()._reset(tensordict, **kwargs)
        saved, self._resume = TensorDict(self._resume, self.batch_size, device=self.device), None
        state = TensorDict({"state": saved["control", "observation"][..., 0, :]}, self.batch_size)
        return super()._reset(state, set_state=True).update(saved)  # every entry as it was saved


def make_env(problem: Problem, num_envs: int, max_steps: int, target_fraction: float, device, seed: int):
    return ResumableEnv(
        problem,
        num_envs=num_envs,
        device=device,
        max_steps=max_steps,
        reset_sampler=TargetMixSampler(target_fraction),
        seed=seed,
    )


def make_exploration_policy(
    env: RASTorchRLEnv, control_actor: TensorDictModule, disturbance_actor: TensorDictModule, sigma: float
) -> TensorDictSequential:
    """Both actors, each followed by Gaussian noise of std ``sigma`` times its box half-width,
    projected back into the box (the authors' sigma 0.1 on normalized actions)."""
    modules = []
    for group, actor in (("control", control_actor), ("disturbance", disturbance_actor)):
        spec = env.full_action_spec[group, "action"]
        half_width = (spec.space.high - spec.space.low)[(0,) * (spec.ndim - 1)] / 2
        noise = AdditiveGaussianModule(
            spec=spec,
            sigma_init=float(sigma),
            sigma_end=float(sigma),
            std=half_width.tolist(),
            action_key=(group, "action"),
            device=env.device,
        )
        modules += [actor, noise]
    return TensorDictSequential(*modules)


def make_collector(env, policy, frames_per_batch: int, init_random_frames: int, device) -> Collector:
    return Collector(
        env,
        policy,
        frames_per_batch=frames_per_batch,
        total_frames=-1,
        init_random_frames=init_random_frames,
        device=device,
        auto_register_policy_transforms=False,  # the policy is stateless: no InitTracker needed
    )


def make_replay_buffer(size: int, batch_size: int, device) -> TensorDictReplayBuffer:
    """Uniform replay of ``size`` transitions, sampled ``batch_size`` at a time."""
    storage = LazyTensorStorage(int(size), device=device)
    return TensorDictReplayBuffer(storage=storage, batch_size=int(batch_size))


def uniform_states(
    problem: Problem,
    n: int,
    h_value: torch.nn.Module | None,
    device,
    value: torch.nn.Module | None = None,
    pool: int = 1,
) -> TensorDictBase:
    """``n`` states drawn uniformly over the sampling box, with the keys a value critic's loss
    reads: the state and its margins, and with the frozen stage-H value ``h_value`` (stage V) its
    ``H(x)``. A value critic's targets go through the known dynamics, so these need no stored
    transition: they cover the box where the policies' episodes rarely go. With the stage's learned
    value ``value`` and ``pool > 1``, they are the ``n`` of ``pool * n`` uniform draws whose
    ``|W(x)|`` is smallest: the states nearest the learned set's boundary ``W = 0``, where the set
    is decided (a rank, so no scale of ``W`` enters). They come from the global torch RNG, so on a
    CPU they resume with the stage, like the exploration noise."""
    x = problem.sample(n * pool, device=device)
    if pool > 1:
        with torch.no_grad():
            nearest = value(x).squeeze(-1).abs().topk(n, largest=False).indices
        x = x[nearest]
    return state_frames(problem, x, h_value)


def state_frames(problem: Problem, x: torch.Tensor, h_value: torch.nn.Module | None) -> TensorDictBase:
    """States ``x`` ``(N, n)`` as frames ``[N, 1]`` with the keys a value critic's loss reads: the
    state, its margins and, with the frozen stage-H value ``h_value`` (stage V), its ``H(x)``."""
    frames = TensorDict(
        {
            TRANSITION_KEYS[0]: x,
            TRANSITION_KEYS[3]: problem.target_margin(x),
            TRANSITION_KEYS[4]: problem.safety_margin(x),
        },
        batch_size=[len(x)],
    ).unsqueeze(1)  # the agent dimension of TorchRL's PettingZoo layout
    return label_h_value(frames, h_value)


def transitions(data: TensorDictBase, h_value: torch.nn.Module | None = None) -> TensorDictBase:
    """Flatten a collector batch ``[num_envs, T]`` into transitions holding ``TRANSITION_KEYS``;
    with the frozen stage-H value ``h_value`` (stage V), also each state's ``H(x)`` at ``H_VALUE``."""
    return label_h_value(data.select(*TRANSITION_KEYS).reshape(-1), h_value)


def label_h_value(frames: TensorDictBase, h_value: torch.nn.Module | None) -> TensorDictBase:
    """``frames`` with each state's stage-H value ``H(x)`` at ``H_VALUE`` (stage V: the frozen
    ``h_value``; ``None``: unchanged)."""
    if h_value is not None:
        with torch.no_grad():
            frames.set(H_VALUE, h_value(frames.get(TRANSITION_KEYS[0])).squeeze(-1))
    return frames
