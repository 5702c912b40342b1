"""PettingZoo ``ParallelEnv`` view of a RAS problem: agents ``control`` and ``disturbance``.

Both agents observe the full state. The game is zero-sum: ``control`` is rewarded with
``gbar = min(g, l)`` of the state it arrives in, ``disturbance`` with its negative. Every
agent's info carries ``target_margin`` and ``safety_margin`` of the current observation
(at reset too). Actions outside their box are clipped; non-finite ones raise.
"""

from __future__ import annotations

import functools

import numpy as np
import torch
from gymnasium import spaces
from pettingzoo import ParallelEnv

from .problem import Problem
from .registry import get_problem

AGENTS = ("control", "disturbance")


class RASParallelEnv(ParallelEnv):
    """One RAS game as a PettingZoo parallel env (single state, float32, CPU).

    Args:
        problem: the :class:`envs.Problem` to play.
        max_steps: episodes are truncated after this many steps.
        terminate_on_failure: end the episode (terminated) when ``l <= 0``.
        render_mode: ``None`` or ``"ansi"`` (a one-line text summary).
    """

    metadata = {"name": "ras_parallel_v0", "render_modes": ["ansi"], "is_parallelizable": True}

    def __init__(
        self,
        problem: Problem,
        max_steps: int = 200,
        terminate_on_failure: bool = False,
        render_mode: str | None = None,
    ):
        if int(max_steps) != max_steps or max_steps < 1:
            raise ValueError(f"max_steps must be a positive integer, got {max_steps!r}")
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}")
        self.problem = problem
        self.max_steps = int(max_steps)
        self.terminate_on_failure = bool(terminate_on_failure)
        self.render_mode = render_mode
        self.possible_agents = list(AGENTS)
        self.agents: list[str] = []
        self._generator = torch.Generator().manual_seed(int(np.random.SeedSequence().entropy % 2**63))
        self._state = torch.zeros(problem.state_dim)
        self._t = 0

    # ----------------------------------------------------------------- spaces
    @functools.cache  # noqa: B019 - PettingZoo requires the same object each call
    def observation_space(self, agent: str) -> spaces.Box:
        self._check_agent(agent)
        return spaces.Box(-np.inf, np.inf, shape=(self.problem.state_dim,), dtype=np.float32)

    @functools.cache  # noqa: B019
    def action_space(self, agent: str) -> spaces.Box:
        self._check_agent(agent)
        low, high = self.problem.control_bounds if agent == "control" else self.problem.disturbance_bounds
        return spaces.Box(np.array(low, np.float32), np.array(high, np.float32), dtype=np.float32)

    def _check_agent(self, agent: str) -> None:
        if agent not in AGENTS:
            raise ValueError(f"unknown agent {agent!r}; agents are {list(AGENTS)}")

    # ----------------------------------------------------------------- API
    def reset(self, seed: int | None = None, options: dict | None = None):
        """Start an episode, uniformly in the sampling box or at ``options["state"]``."""
        if seed is not None:
            self._generator.manual_seed(int(seed))
        state = None if options is None else options.get("state")
        if state is None:
            self._state = self.problem.sample(1, generator=self._generator)[0]
        else:
            self._state = self._validated_state(state)
        self._t = 0
        self.agents = list(AGENTS)
        obs, infos = self._observe()
        return obs, infos

    def step(self, actions: dict):
        if not self.agents:
            raise RuntimeError("step() called on a finished episode; call reset() first")
        missing = [a for a in AGENTS if a not in actions]
        if missing:
            raise ValueError(f"missing action(s) for agent(s) {missing}")
        u = self._validated_action("control", actions["control"], self.problem.control_dim)
        d = self._validated_action("disturbance", actions["disturbance"], self.problem.disturbance_dim)
        self._state = self.problem.step(self._state, u, d)
        self._t += 1
        obs, infos = self._observe()
        gbar = min(infos["control"]["target_margin"], infos["control"]["safety_margin"])
        rewards = {"control": gbar, "disturbance": -gbar}
        failed = self.terminate_on_failure and infos["control"]["safety_margin"] <= 0
        truncated = (not failed) and self._t >= self.max_steps
        terminations = dict.fromkeys(AGENTS, bool(failed))
        truncations = dict.fromkeys(AGENTS, bool(truncated))
        if failed or truncated:
            self.agents = []
        return obs, rewards, terminations, truncations, infos

    def render(self):
        if self.render_mode == "ansi":
            g = float(self.problem.target_margin(self._state))
            l = float(self.problem.safety_margin(self._state))
            state = ", ".join(f"{n}={v:+.3f}" for n, v in zip(self.problem.state_names, self._state.tolist()))
            return f"t={self._t} {state} g={g:+.3f} l={l:+.3f}"
        return None

    def state(self) -> np.ndarray:
        return self._state.numpy().copy()

    def close(self):
        pass

    # ----------------------------------------------------------------- helpers
    def _observe(self):
        obs = self._state.numpy().copy()
        g = float(self.problem.target_margin(self._state))
        l = float(self.problem.safety_margin(self._state))
        info = {"target_margin": np.float32(g), "safety_margin": np.float32(l)}
        return {a: obs.copy() for a in AGENTS}, {a: dict(info) for a in AGENTS}

    def _validated_state(self, state) -> torch.Tensor:
        x = torch.as_tensor(np.asarray(state, dtype=np.float32))
        if x.shape != (self.problem.state_dim,):
            raise ValueError(
                f"{self.problem.name}: reset state must have shape ({self.problem.state_dim},), "
                f"got {tuple(x.shape)}"
            )
        self.problem.check_finite(x, "reset state")
        return x

    def _validated_action(self, agent: str, action, dim: int) -> torch.Tensor:
        a = torch.as_tensor(np.asarray(action, dtype=np.float32)).reshape(-1)
        if a.shape != (dim,):
            raise ValueError(
                f"{self.problem.name}: action of agent {agent!r} must have {dim} entries, "
                f"got shape {np.shape(action)}"
            )
        self.problem.check_finite(a, f"action of agent {agent!r}")
        return a


def make_parallel_env(
    name: str,
    max_steps: int = 200,
    render_mode: str | None = None,
    terminate_on_failure: bool = False,
    **overrides,
) -> RASParallelEnv:
    """The PettingZoo parallel env of problem ``name`` (constants overridable)."""
    return RASParallelEnv(
        get_problem(name, **overrides),
        max_steps=max_steps,
        terminate_on_failure=terminate_on_failure,
        render_mode=render_mode,
    )
