"""Max-min DDPG for reachability games: one critic shared by a maximizing control actor and a
minimizing disturbance actor (paper Algorithm 1; what TorchRL's per-group losses do not ship).

Critic loss: ``(W(x) - y(x))^2`` with the stage's target ``y`` (see :mod:`ras_torchrl.targets`);
the next value comes from the target networks,

    critic="q":      W = Q(x, u, d),  next = Q'(x', pi_u'(x'), pi_d'(x'))  with x' from the batch
    critic="value":  W = V(x),        next = V'(f(x, pi_u'(x), pi_d'(x)))   through the known dynamics.

Actor loss: ``-W(x, pi_u(x), pi_d(x))`` with the critic frozen and the disturbance's gradient
reversed, so one backward pass makes ``pi_u`` ascend and ``pi_d`` descend the same critic.

With ``network.asinh_scale = c > 0`` the critic has two heads: the set's value, learned as
``w = asinh(W / c)`` (``AsinhScale``; the regression is in ``w``, the targets on ``W``), and a
plain value that the actors ascend and descend, regressed on its own target (README, "Critic in
asinh space").

With ``target_steps = k > 1`` (``critic="value"``) the target backs up ``k`` steps along the
target actors' path through ``f``, ``min(avoid_0, max(reach_0, gamma min(avoid_1, ... gamma
V'(x_k))))``: where the actors come to rest (``x_1 = x_0``) a value is ``gamma^k`` times itself,
so a false positive there shrinks by ``1 - gamma^k`` per backup instead of ``1 - gamma``. With
``disturbance_corners`` the path's disturbance at each step is the candidate (``pi_d'`` or a box
corner) with the lowest ``V'`` one step on, as in the last backup's ``min_d``.

With ``network.ensemble = n > 1`` (README, "Stabilising stage V") ``W`` is the lowest of the
critic's ``n`` members (twin critics for 2, see :mod:`ras_torchrl.networks`).
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictParams
from tensordict.utils import NestedKey, unravel_key
from torchrl.objectives import LossModule
from torchrl.objectives.utils import distance_loss, hold_out_net

from envs import Problem

from .data import H_VALUE
from .networks import Actor, box_corners, candidate_game, combine_members, saturation_penalty
from .targets import TargetRule, bellman_target

LOSS_FUNCTIONS = ("l2", "l1", "smooth_l1")


def _tuple(key: NestedKey) -> tuple:
    return (key,) if isinstance(key, str) else tuple(key)


def swap_slots(params: TensorDictParams, module: torch.nn.Module) -> list:
    """``(entries, name, tensor)`` for each leaf of ``params``: the ``_parameters`` or ``_buffers``
    dict of ``module``'s submodule that holds it, its name there, and the tensor to put in."""
    slots = []
    for key, tensor in params.flatten_keys(".").items():
        path, _, name = key.rpartition(".")
        sub = module.get_submodule(path)
        slots.append((sub._parameters if name in sub._parameters else sub._buffers, name, tensor))
    return slots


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
        loss_function: ``"l2"``, ``"l1"`` or ``"smooth_l1"`` (TorchRL's ``distance_loss``).
        corners: ``critic="value"``: each box with at most this many corners adds them to the
            target actors' actions as candidates (``max_u min_d`` over them, :meth:`_candidate_game`).
        disturbance_corners: the same for the disturbance box alone (the larger of the two counts
            applies to it): the targets' ``min_d`` then also ranges over its corners, where a
            control-affine system's worst case lies, so ``W`` does not trust a disturbance actor
            that missed it; a minimum only lowers the target, so it adds no overestimate. The
            control actor then ascends the same minimum (:meth:`loss_actor`).
        target_steps: ``critic="value"``: the backups of each target along the target actors'
            path (:meth:`targets`; 1: the paper's one-step target).
        value_floor: the lowest target (< 0; ``None``: none). The backup's signs do not depend on
            the depth of its negative values, so the sets do not either.

    The batch's keys are those of TorchRL's PettingZoo layout by default; ``set_keys(...)`` plugs
    in another (e.g. ``observation=("agents", "observation")``). ``loss_value`` writes each state's
    ``|TD error|`` at the ``priority`` key, for a ``PrioritizedReplayBuffer``, and weights the loss
    by ``priority_weight`` where the batch has it.
    """

    @dataclass
    class _AcceptedKeys:
        """The batch keys the loss reads (``set_keys(name=key)`` changes them)."""

        observation: NestedKey = ("control", "observation")
        control_action: NestedKey = ("control", "action")
        disturbance_action: NestedKey = ("disturbance", "action")
        target_margin: NestedKey = ("control", "info", "target_margin")
        safety_margin: NestedKey = ("control", "info", "safety_margin")
        h_value: NestedKey = H_VALUE  # stage V, optional: H(x) labelled in the buffer
        priority: NestedKey = "td_error"
        priority_weight: NestedKey = "priority_weight"

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys
    out_keys = ["loss_value", "loss_actor", "pred_value", "target_value"]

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
        loss_function: str = "l2",
        corners: int = 0,
        disturbance_corners: int = 0,
        target_steps: int = 1,
        saturation_bound: float | None = None,
        value_floor: float | None = None,
    ):
        super().__init__()  # the arguments were checked with the config (ras_torchrl.config)
        self.convert_to_functional(control_actor, "control_actor", create_target_params=True)
        self.convert_to_functional(disturbance_actor, "disturbance_actor", create_target_params=True)
        self.convert_to_functional(critic, "critic", create_target_params=True)
        self.rule = rule
        self.problem = problem
        self.critic_type = critic_type
        #: the discount, a (non-persistent) buffer: it moves with the loss's device
        self.register_buffer("gamma", torch.tensor(float(gamma)), persistent=False)
        self.loss_function = loss_function
        self.target_steps = int(target_steps)
        #: the actors' pre-activations are held within this bound (``saturation_penalty``); None: free
        self.saturation_bound = saturation_bound
        #: the targets are raised to at least this (< 0; ``algo.stages.<S>.value_floor``); None: free
        self.value_floor = value_floor
        #: per network, the slots through which :meth:`_target` swaps its target parameters in
        self._target_slots: dict[str, list] = {}
        #: candidate actions (critic="value"): the corners of each box with at most ``corners`` of
        #: them, besides the target actors' actions (buffers: they move with the loss's device)
        self.register_buffer(
            "control_corners",
            box_corners(problem.control_low, problem.control_high, corners),
            persistent=False,
        )
        self.register_buffer(
            "disturbance_corners",
            box_corners(problem.disturbance_low, problem.disturbance_high, max(corners, disturbance_corners)),
            persistent=False,
        )
        self.candidates = critic_type == "value" and bool(
            len(self.control_corners) + len(self.disturbance_corners)
        )
        output = getattr(critic.module, "output", None)
        #: ``W -> w``, the space of the critic's regression (identity, or ``asinh(W / c)`` for a
        #: critic with an ``AsinhScale`` output)
        self.regression_space = output.inverse if output is not None else (lambda w: w)
        #: an asinh critic has two heads: a plain value for the actors (the first) and the set's (last)
        self.policy_head = output is not None and output.scale > 0
        self._set_in_keys()

    def _set_in_keys(self) -> None:
        k = self.tensor_keys
        keys = [k.observation, k.target_margin, k.safety_margin]
        if self.critic_type == "q":
            keys += [k.control_action, k.disturbance_action, ("next", *_tuple(k.observation))]
        self.in_keys = [unravel_key(key) for key in keys]

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        self._set_in_keys()  # no value estimator: the targets are the stage's own (TargetRule)

    # ----------------------------------------------------------------- pieces
    # The online modules hold the online parameters (shared with ``*_params``); only the target
    # networks need swapping in, :meth:`_target`.
    @contextlib.contextmanager
    def _target(self, name: str):
        """Network ``name`` (``"control_actor"``, ``"disturbance_actor"``, ``"critic"``) with its
        target parameters, for the block. What ``target_<name>_params.to_module`` does, through
        slots found once (``to_module`` costs about 0.1 ms a call; these targets make up to nine
        calls an update); moving the loss (``_apply``) finds them again."""
        slots = self._target_slots.get(name)
        if slots is None:
            params = getattr(self, f"target_{name}_params")
            slots = self._target_slots[name] = swap_slots(params, getattr(self, name))
        online = [entries[key] for entries, key, _ in slots]
        for entries, key, tensor in slots:
            entries[key] = tensor
        try:
            yield
        finally:
            for (entries, key, _), tensor in zip(slots, online):
                entries[key] = tensor

    def _apply(self, *args, **kwargs):
        self._target_slots = {}
        return super()._apply(*args, **kwargs)

    def _act(self, x: torch.Tensor, which: str, target: bool = False) -> torch.Tensor:
        module = getattr(self, f"{which}_actor")
        if not target:
            return module.module(x)
        with self._target(f"{which}_actor"):
            return module.module(x)

    def _act_preactivated(self, x: torch.Tensor, which: str) -> tuple[torch.Tensor, torch.Tensor | None]:
        """The online actor's action and, for a tanh actor, its pre-activation from the same pass
        (the best response's frozen control has none)."""
        actor = getattr(self, f"{which}_actor").module
        if not isinstance(actor, Actor):
            return actor(x), None
        z = actor.preactivation(x)
        return actor.squash(z), z

    def _critic_heads(self, x, u, d, target: bool = False) -> torch.Tensor:
        """``Q(x, u, d)``, or ``V(f(x, u, d))`` (``V(x)`` where ``u`` is ``None``): every ensemble
        member's heads from one pass, ``[B, members, heads]`` (the last head is the set's value;
        a two-head critic's first is the actors')."""
        if self.critic_type == "value" and u is not None:
            x = self.problem.step(x, u, d)
        args = (x, u, d) if self.critic_type == "q" else (x,)
        if not target:
            return self.critic.module.heads(*args)
        with self._target("critic"):
            return self.critic.module.heads(*args)

    def _next_values(self, td: TensorDictBase) -> torch.Tensor:
        """The target networks' next value, every head, ``[B, 1, heads]``: ``W'(f(x, pi_u'(x),
        pi_d'(x)))`` through the known dynamics (``critic="value"``), or ``Q'(x', pi_u'(x'),
        pi_d'(x'))`` at the batch's next state ``x'`` (``critic="q"``); the lowest member of an
        ensemble, per head; with corners (``critic="value"``), ``max_u min_d W'(f(x, u, d))`` over
        the candidates (:meth:`_candidate_game`)."""
        k = self.tensor_keys
        x = td.get(("next", *_tuple(k.observation)) if self.critic_type == "q" else k.observation)
        return self._bootstrap(x)

    def _bootstrap(self, x: torch.Tensor) -> torch.Tensor:
        """The target networks' value at the target actors' play at ``x``, every head: ``W'(f(x, u,
        d))`` (``critic="value"``) or ``Q'(x, u, d)`` (``critic="q"``)."""
        u, d = self._act(x, "control", target=True), self._act(x, "disturbance", target=True)
        if self.candidates:
            return self._candidate_game(x, u, d)
        value = self._critic_heads(x, u, d, target=True)
        return combine_members(value.transpose(-1, -2)).squeeze(-1)

    def _member_min(self, x: torch.Tensor) -> torch.Tensor:
        """The critic's heads at ``x``, the lowest ensemble member's per head, ``[..., heads]``."""
        return combine_members(self.critic.module.heads(x).transpose(-1, -2)).squeeze(-1)

    def _candidate_game(self, x, u, d) -> torch.Tensor:
        """``max_u min_d W'(f(x, u, d))``, every head, over the candidates ``u`` in ``{pi_u'(x)} +
        control corners`` and ``d`` in ``{pi_d'(x)} + disturbance corners`` (:func:`candidate_game`:
        the actors' play is one of them; ``StageNetworks.control_policy`` plays the winner)."""
        with self._target("critic"):
            _, w = candidate_game(
                self.problem,
                self._member_min,
                x,
                u,
                d,
                self.control_corners,
                self.disturbance_corners,
            )
        return w.amin(1).amax(0)

    def _path_disturbance(self, x, u, d) -> torch.Tensor:
        """The disturbance of one step of a target's path: with disturbance corners
        (``critic="value"``), the candidate (``pi_d'(x)`` or a corner) that minimises the target
        critic's ``W'(f(x, u, d))``, the worst case that the path's last backup also takes; else
        ``pi_d'(x)``."""
        if not (self.critic_type == "value" and len(self.disturbance_corners)):
            return d
        empty = self.control_corners[:0]
        with self._target("critic"):
            _, w = candidate_game(self.problem, self._member_min, x, u, d, empty, self.disturbance_corners)
        flat = d.reshape(-1, d.shape[-1])
        cd = torch.cat((flat[None], self.disturbance_corners[:, None].expand(-1, len(flat), -1)))
        worst = w[0, ..., -1].reshape(len(cd), -1).argmin(0)
        return cd[worst, torch.arange(len(flat), device=d.device)].reshape(d.shape)

    def targets(self, td: TensorDictBase) -> torch.Tensor:
        """The stage's Bellman target at the batch for every head, ``[B, 1, heads]``: one backup
        of the target networks' next value (:meth:`_next_values`), or ``target_steps`` backups
        along the target actors' path through ``f`` to the value after it. One pass serves both
        heads of a two-head critic: they share the path and the target critic's forward."""
        k = self.tensor_keys
        x = td.get(k.observation)
        backups = [self.rule(x, td.get(k.target_margin), td.get(k.safety_margin), td.get(k.h_value, None))]
        for _ in range(1, self.target_steps):
            u, d = self._act(x, "control", target=True), self._act(x, "disturbance", target=True)
            x = self.problem.step(x, u, self._path_disturbance(x, u, d))
            backups.append(self.rule(x, self.problem.target_margin(x), self.problem.safety_margin(x)))
        value = self._next_values(td) if self.target_steps == 1 else self._bootstrap(x)
        for avoid, reach in reversed(backups):
            value = bellman_target(
                avoid[..., None], reach[..., None], value, self.gamma, self.rule.undiscounted
            )
        return value if self.value_floor is None else value.clamp(min=self.value_floor)

    def values(self, td: TensorDictBase) -> torch.Tensor:
        """The online critic at the batch, ``[B, 1, members, heads]``: ``Q(x, u, d)`` of the stored
        actions, or ``V(x)`` (the last head is the set's value; a two-head critic's first is the
        actors')."""
        k = self.tensor_keys
        x = td.get(k.observation)
        if self.critic_type == "q":
            return self._critic_heads(x, td.get(k.control_action), td.get(k.disturbance_action))
        return self._critic_heads(x, None, None)

    # ----------------------------------------------------------------- losses
    def loss_value(self, td: TensorDictBase) -> tuple[torch.Tensor, dict]:
        """The critic's regression on the stage's Bellman target (written back: ``|TD error|``);
        a two-head critic's actors' head regresses on its own target, in ``W``."""
        k = self.tensor_keys
        with torch.no_grad():
            targets = self.targets(td)
        preds = self.values(td)  # [*B, members, heads]
        targets = targets.unsqueeze(-2).expand_as(preds)
        pred, target = preds[..., -1], targets[..., -1]
        w_pred, w_target = self.regression_space(pred), self.regression_space(target)
        loss = distance_loss(w_pred, w_target, self.loss_function)
        delta = (w_pred - w_target).detach().abs()
        if self.policy_head:
            loss = loss + distance_loss(preds[..., 0], targets[..., 0], self.loss_function)
        td.set(k.priority, delta.reshape(*td.shape, -1).mean(-1))
        weights = self._maybe_get_priority_weight(td)
        if weights is not None:
            loss = loss * weights.reshape(*weights.shape, *([1] * (loss.ndim - weights.ndim)))
        return loss.mean(), {"pred_value": pred.detach().mean(), "target_value": target.mean()}

    def loss_actor(self, td: TensorDictBase) -> torch.Tensor:
        """``-W(x, pi_u(x), pi_d(x))``: ``pi_u`` ascends the frozen critic, ``pi_d`` descends it.
        With disturbance corners (``critic="value"``), ``pi_u`` ascends what the targets back up,
        ``min_d W(f(x, pi_u(x), d))`` over ``pi_d``'s action and the corners, and ``pi_d`` descends
        ``W`` at ``pi_u``'s action."""
        x = td.get(self.tensor_keys.observation).detach()
        (u, zu), (d, zd) = self._act_preactivated(x, "control"), self._act_preactivated(x, "disturbance")
        # the actors' head: the first (a two-head critic's plain value; the only one otherwise)
        head = lambda nxt: combine_members(self.critic.module.heads(nxt)[..., 0])  # noqa: E731
        with hold_out_net(self.critic):  # the critic is a fixed landscape for the actors
            if not (self.critic_type == "value" and len(self.disturbance_corners)):
                loss = -combine_members(self._critic_heads(x, u, reverse_gradient(d))[..., 0]).mean()
            else:
                descent = combine_members(self._critic_heads(x, u.detach(), reverse_gradient(d))[..., 0])
                empty = self.control_corners[:0]
                _, w = candidate_game(self.problem, head, x, u, d.detach(), empty, self.disturbance_corners)
                loss = -(w[0].amin(0) + descent).mean()
        if self.saturation_bound is not None:
            bounded = (z for z in (zu, zd) if z is not None)
            loss = loss + sum(saturation_penalty(z, self.saturation_bound).mean() for z in bounded)
        return loss

    def forward(self, td: TensorDictBase) -> TensorDict:
        loss_value, info = self.loss_value(td)
        return TensorDict({"loss_value": loss_value, "loss_actor": self.loss_actor(td), **info}, [])
