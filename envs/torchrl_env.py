"""Native batched TorchRL env of a RAS problem, with the key layout of TorchRL's PettingZoo wrapper.

All ``num_envs`` games live in one tensor and advance with one call of ``Problem.step``.
The env is stateless in the TorchRL sense (like ``PendulumEnv``): the state is read from
``("control", "observation")`` of the input TensorDict, the step count from
``"step_count"``. Keys (``B = num_envs``, one agent per group)::

    ("control" | "disturbance", "observation")           [B, 1, n]   the full state
    ("control" | "disturbance", "info", "target_margin") [B, 1]      g of the observation
    ("control" | "disturbance", "info", "safety_margin") [B, 1]      l of the observation
    ("control", "action") [B, 1, m_u], ("disturbance", "action") [B, 1, m_d]
    ("control" | "disturbance", "reward")                [B, 1, 1]   +/- min(g, l) of the next state
    ("control" | "disturbance", "done" | "terminated" | "truncated") [B, 1, 1]
    "done" | "terminated" | "truncated" [B, 1], "step_count" [B, 1]

Reset to given states with ``env.reset(TensorDict({"state": x}, [B]), set_state=True)``;
other resets draw states uniformly from the sampling box (or from ``reset_sampler``).
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from .parallel import AGENTS
from .problem import Problem
from .registry import get_problem

ResetSampler = Callable[[Problem, int, torch.Generator], torch.Tensor]
_DONE_KEYS = ("done", "terminated", "truncated")


class RASTorchRLEnv(EnvBase):
    """``num_envs`` copies of a RAS game in one tensor.

    Args:
        problem: the :class:`envs.Problem` to play.
        num_envs: batch size.
        device: where the states live.
        max_steps: per-env truncation horizon.
        terminate_on_failure: end an env's episode (terminated) when ``l <= 0``.
        reset_sampler: ``(problem, n, generator) -> states [n, state_dim]`` for random resets;
            default: uniform over the problem's sampling box.
        seed: seed of the env's own generator.
    """

    batch_locked = True
    _supports_set_state = True

    def __init__(
        self,
        problem: Problem,
        num_envs: int,
        device: torch.device | str = "cpu",
        max_steps: int = 200,
        terminate_on_failure: bool = False,
        reset_sampler: ResetSampler | None = None,
        seed: int | None = None,
    ):
        if int(num_envs) != num_envs or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        if int(max_steps) != max_steps or max_steps < 1:
            raise ValueError(f"max_steps must be a positive integer, got {max_steps!r}")
        super().__init__(device=device, batch_size=torch.Size([int(num_envs)]))
        self.problem = problem
        self.max_steps = int(max_steps)
        self.terminate_on_failure = bool(terminate_on_failure)
        self.reset_sampler = reset_sampler
        self.rng = torch.Generator(device=self.device)
        self._set_seed(seed)
        self._make_specs()

    # ----------------------------------------------------------------- specs
    def _make_specs(self) -> None:
        B, dev, p = self.batch_size, self.device, self.problem
        group_shape = (*B, 1)

        def group(**leaves):
            return Composite(leaves, shape=group_shape, device=dev)

        def info():
            return group(
                target_margin=Unbounded(group_shape, device=dev),
                safety_margin=Unbounded(group_shape, device=dev),
            )

        def flags(shape):
            return {k: Categorical(2, shape=shape, dtype=torch.bool, device=dev) for k in _DONE_KEYS}

        obs = {
            agent: group(observation=Unbounded((*group_shape, p.state_dim), device=dev), info=info())
            for agent in AGENTS
        }
        self.observation_spec = Composite(
            obs,
            step_count=Bounded(0, self.max_steps, shape=(*B, 1), dtype=torch.int64, device=dev),
            shape=B,
            device=dev,
        )
        self.action_spec = Composite(
            {
                agent: group(
                    action=Bounded(
                        low.to(dev).expand(*group_shape, low.numel()),
                        high.to(dev).expand(*group_shape, high.numel()),
                        shape=(*group_shape, low.numel()),
                        device=dev,
                    )
                )
                for agent, (low, high) in zip(
                    AGENTS,
                    ((p.control_low, p.control_high), (p.disturbance_low, p.disturbance_high)),
                )
            },
            shape=B,
            device=dev,
        )
        self.reward_spec = Composite(
            {agent: group(reward=Unbounded((*group_shape, 1), device=dev)) for agent in AGENTS},
            shape=B,
            device=dev,
        )
        self.done_spec = Composite(
            {**flags((*B, 1)), **{agent: group(**flags((*group_shape, 1))) for agent in AGENTS}},
            shape=B,
            device=dev,
        )

    def _set_seed(self, seed: int | None) -> None:
        if seed is None:
            seed = int(torch.empty((), dtype=torch.int64).random_().item())
        self.rng.manual_seed(int(seed))

    # ----------------------------------------------------------------- output
    def _output(self, x: torch.Tensor, step_count: torch.Tensor) -> dict:
        """Observation and info entries of every group for states ``x`` [B, n]."""
        g = self.problem.target_margin(x).unsqueeze(-1)
        l = self.problem.safety_margin(x).unsqueeze(-1)
        gs = (*self.batch_size, 1)
        info = TensorDict({"target_margin": g, "safety_margin": l}, batch_size=gs, device=self.device)
        group = {"observation": x.unsqueeze(-2), "info": info}
        return {"step_count": step_count, **{agent: dict(group) for agent in AGENTS}}, g, l

    def _td(self, data: dict) -> TensorDict:
        gs = (*self.batch_size, 1)
        for agent in AGENTS:
            data[agent] = TensorDict(data[agent], batch_size=gs, device=self.device)
        return TensorDict(data, batch_size=self.batch_size, device=self.device)

    # ----------------------------------------------------------------- reset
    def _reset(self, tensordict: TensorDictBase | None = None, set_state: bool = False, **kwargs):
        n = self.batch_size[0]
        if set_state:
            x = tensordict.get("state", None) if tensordict is not None else None
            if x is None:
                raise ValueError(
                    "reset(set_state=True) needs the start states under the key 'state', "
                    f"shape [{n}, {self.problem.state_dim}]"
                )
            x = torch.as_tensor(x, device=self.device, dtype=torch.float32)
            if x.shape != (n, self.problem.state_dim):
                raise ValueError(
                    f"{self.problem.name}: reset 'state' must have shape [{n}, {self.problem.state_dim}], "
                    f"got {list(x.shape)}"
                )
            self.problem.check_finite(x, "reset state")
        elif self.reset_sampler is not None:
            x = self.reset_sampler(self.problem, n, self.rng).to(self.device, torch.float32)
        else:
            x = self.problem.sample(n, generator=self.rng, device=self.device)
        data, _, _ = self._output(x, torch.zeros(n, 1, dtype=torch.int64, device=self.device))
        false = torch.zeros(n, 1, dtype=torch.bool, device=self.device)
        data.update({k: false for k in _DONE_KEYS})
        for agent in AGENTS:
            data[agent] = {**data[agent], **{k: false.unsqueeze(-1) for k in _DONE_KEYS}}
        return self._td(data)

    # ----------------------------------------------------------------- step
    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        x = tensordict.get(("control", "observation"))[..., 0, :]
        u = tensordict.get(("control", "action"))[..., 0, :]
        d = tensordict.get(("disturbance", "action"))[..., 0, :]
        self.problem.check_finite(u, "action of agent 'control'")
        self.problem.check_finite(d, "action of agent 'disturbance'")
        x_next = self.problem.step(x, u, d)
        step_count = tensordict.get("step_count") + 1
        data, g, l = self._output(x_next, step_count)
        gbar = torch.minimum(g, l).unsqueeze(-1)
        if self.terminate_on_failure:
            terminated = l <= 0
        else:
            terminated = torch.zeros_like(l, dtype=torch.bool)
        truncated = (step_count >= self.max_steps) & ~terminated
        done = terminated | truncated
        flags = {"done": done, "terminated": terminated, "truncated": truncated}
        data.update(flags)
        group_flags = {k: v.unsqueeze(-1) for k, v in flags.items()}
        data["control"] = {**data["control"], "reward": gbar, **group_flags}
        data["disturbance"] = {**data["disturbance"], "reward": -gbar, **group_flags}
        return self._td(data)


def make_torchrl_env(
    name: str,
    num_envs: int,
    device: torch.device | str = "cpu",
    max_steps: int = 200,
    terminate_on_failure: bool = False,
    reset_sampler: ResetSampler | None = None,
    seed: int | None = None,
    **overrides,
) -> RASTorchRLEnv:
    """The batched TorchRL env of problem ``name`` (constants overridable)."""
    return RASTorchRLEnv(
        get_problem(name, **overrides),
        num_envs=num_envs,
        device=device,
        max_steps=max_steps,
        terminate_on_failure=terminate_on_failure,
        reset_sampler=reset_sampler,
        seed=seed,
    )
