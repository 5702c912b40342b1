"""Max-min DDPG for reachability games: one critic shared by a maximizing control actor and a
minimizing disturbance actor (paper Algorithm 1; what TorchRL's per-group losses do not ship).

Critic loss: ``(W(x) - y(x))^2`` with the stage's target ``y`` (see :mod:`ras_torchrl.targets`);
the next value comes from the target networks,

    critic="q":      W = Q(x, u, d),  next = Q'(x', pi_u'(x'), pi_d'(x'))  with x' from the batch
    critic="value":  W = V(x),        next = V'(f(x, pi_u'(x), pi_d'(x)))   through the known dynamics.

Actor loss: ``-W(x, pi_u(x), pi_d(x))`` with the critic frozen and the disturbance's gradient
reversed, so one backward pass makes ``pi_u`` ascend and ``pi_d`` descend the same critic.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictParams
from torchrl.objectives import LossModule

from envs import Problem

from .networks import CONTROL_OBS
from .targets import TargetRule, bellman_target


def reverse_gradient(x: torch.Tensor) -> torch.Tensor:
    """Identity in the forward pass, gradient times -1 in the backward pass."""
    return 2 * x.detach() - x


class MaxMinDDPGLoss(LossModule):
    """Loss of one stage (H, V or RA) of the two-step RAS framework.

    Args:
        control_actor, disturbance_actor, critic: TensorDict modules of :mod:`ras_torchrl.networks`.
        rule: the stage's :class:`TargetRule`.
        problem: the game (its dynamics ``f`` are used by ``critic="value"``).
        critic_type: ``"q"`` or ``"value"``.
        gamma: discount factor in (0, 1).
    """

    control_actor: TensorDictModule
    disturbance_actor: TensorDictModule
    critic: TensorDictModule
    control_actor_params: TensorDictParams
    disturbance_actor_params: TensorDictParams
    critic_params: TensorDictParams
    target_control_actor_params: TensorDictParams
    target_disturbance_actor_params: TensorDictParams
    target_critic_params: TensorDictParams

    def __init__(
        self,
        control_actor: TensorDictModule,
        disturbance_actor: TensorDictModule,
        critic: TensorDictModule,
        rule: TargetRule,
        problem: Problem,
        critic_type: str,
        gamma: float = 0.95,
    ):
        super().__init__()
        if not 0.0 < gamma < 1.0:
            raise ValueError(f"gamma must be in (0, 1), got {gamma}")
        if critic_type not in ("q", "value"):
            raise ValueError(f"unknown critic {critic_type!r}; valid: q, value")
        self.convert_to_functional(control_actor, "control_actor", create_target_params=True)
        self.convert_to_functional(disturbance_actor, "disturbance_actor", create_target_params=True)
        self.convert_to_functional(critic, "critic", create_target_params=True)
        self.rule = rule
        self.problem = problem
        self.critic_type = critic_type
        self.gamma = float(gamma)

    # ----------------------------------------------------------------- pieces
    # The online modules hold the online parameters (shared with ``*_params``); only the target
    # networks need ``to_module``, which is the expensive part of a functional call.
    def _act(self, x: torch.Tensor, which: str, target: bool = False) -> torch.Tensor:
        module = getattr(self, f"{which}_actor")
        if not target:
            return module.module(x)
        with getattr(self, f"target_{which}_actor_params").to_module(module):
            return module.module(x)

    def _critic_value(self, x, u, d, target: bool = False) -> torch.Tensor:
        """``Q(x, u, d)``, or ``V(f(x, u, d))`` (``V(x)`` where ``u`` is ``None``)."""
        if self.critic_type == "value" and u is not None:
            x = self.problem.step(x, u, d)
        args = (x, u, d) if self.critic_type == "q" else (x,)
        if not target:
            return self.critic.module(*args)
        with self.target_critic_params.to_module(self.critic):
            return self.critic.module(*args)

    def next_value(self, td: TensorDictBase) -> torch.Tensor:
        """Target-network estimate of ``max_u min_d W(f(x, u, d))``, shape ``[B, 1]``."""
        x = td.get(CONTROL_OBS)
        if self.critic_type == "q":
            x = td.get(("next", *CONTROL_OBS))
        u = self._act(x, "control", target=True)
        d = self._act(x, "disturbance", target=True)
        return self._critic_value(x, u, d, target=True).squeeze(-1)

    def value(self, td: TensorDictBase) -> torch.Tensor:
        """The online critic at the batch: ``Q(x, u, d)`` of the stored actions, or ``V(x)``."""
        x = td.get(CONTROL_OBS)
        if self.critic_type == "q":
            u, d = td.get(("control", "action")), td.get(("disturbance", "action"))
            return self._critic_value(x, u, d).squeeze(-1)
        return self._critic_value(x, None, None).squeeze(-1)

    # ----------------------------------------------------------------- losses
    def loss_critic(self, td: TensorDictBase) -> tuple[torch.Tensor, dict]:
        with torch.no_grad():
            avoid, reach = self.rule(td)
            target = bellman_target(avoid, reach, self.next_value(td), self.gamma, self.rule.undiscounted)
        pred = self.value(td)
        loss = (pred - target).pow(2).mean()
        return loss, {"value_mean": pred.detach().mean(), "target_mean": target.mean()}

    def loss_actors(self, td: TensorDictBase) -> torch.Tensor:
        x = td.get(CONTROL_OBS).detach()
        u = self._act(x, "control")
        d = reverse_gradient(self._act(x, "disturbance"))
        self.critic.requires_grad_(False)  # the critic is a fixed landscape for the actors
        try:
            return -self._critic_value(x, u, d).mean()
        finally:
            self.critic.requires_grad_(True)

    def forward(self, td: TensorDictBase) -> TensorDict:
        loss_critic, info = self.loss_critic(td)
        return TensorDict({"loss_critic": loss_critic, "loss_actors": self.loss_actors(td), **info}, [])
