"""Learning side of a stage: its networks, the max-min loss, the optimisers, and one update.

One update on a batch ``B`` of stored transitions (paper Algorithm 1; :mod:`ras_torchrl.loss`),
with ``phi`` the critic ``W``, ``theta_u`` the control actor ``pi_u``, ``theta_d`` the disturbance
actor ``pi_d`` and primes their target copies:

    critic:   phi     <- Adam(phi,     grad_phi   mean_B (W_phi(x) - y(x))^2)
    actors:   theta_u <- Adam(theta_u, -grad_theta_u mean_B W_phi(x, pi_u(x), pi_d(x)))   (ascent)
              theta_d <- Adam(theta_d, +grad_theta_d mean_B W_phi(x, pi_u(x), pi_d(x)))   (descent)
              every ``optim.actor_update_interval``-th update
    targets:  phi', theta' <- tau (phi, theta) + (1 - tau) (phi', theta')                 (SoftUpdate)

``y`` is the stage's Bellman target from the target networks (:mod:`ras_torchrl.targets`: the only
thing in which stages H, V and RA differ); each network's gradient is clipped to the norm
``optim.max_grad_norm``. The best-response adversary trains its disturbance with the same
:meth:`Learner.update`, the control frozen
(:func:`ras_torchrl.verification.best_response.train_best_response`).
"""

from __future__ import annotations

import logging

import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from torch import nn
from torchrl.objectives import SoftUpdate

from envs import Problem

from .loss import MaxMinDDPGLoss
from .networks import StageNetworks
from .targets import TargetRule

log = logging.getLogger(__name__)


def stage_network(cfg: DictConfig, stage: str) -> dict:
    """The network config of ``stage``: ``algo.network`` with the non-null keys of
    ``algo.stages.<stage>.network`` on top (the authors' code, too, sizes each stage's networks)."""
    override = OmegaConf.to_container(cfg.stages[stage].get("network") or {})
    mine = {k: v for k, v in override.items() if v is not None}
    return {"critic": cfg.critic, **OmegaConf.to_container(cfg.network), **mine}


def target_steps(cfg: DictConfig, stage: str) -> int:
    """``algo.stages.<stage>.target_steps`` with a value critic; 1 with a Q critic, whose targets
    come from stored transitions (the path needs the known ``f``)."""
    steps = int(cfg.stages[stage].target_steps)
    if steps > 1 and cfg.critic != "value":
        log.info("stage %s: a Q critic backs up one step (target_steps needs critic=value)", stage)
        return 1
    return steps


def stage_gamma(cfg: DictConfig, stage: str) -> float:
    """The discount of ``stage``: ``algo.stages.<stage>.gamma``, else ``algo.gamma``."""
    return float(cfg.stages[stage].get("gamma") or cfg.gamma)


def value_floor(problem: Problem, cfg: DictConfig, stage: str, rule: TargetRule) -> float | None:
    """The lowest target of ``stage`` (``algo.stages.<stage>.value_floor`` times its largest
    positive value, below 0), or ``None``."""
    factor = cfg.stages[stage].get("value_floor")
    return None if factor is None else -float(factor) * rule.largest_value(problem)


def make_networks(problem: Problem, cfg: DictConfig, stage: str, rule: TargetRule) -> StageNetworks:
    """``pi_u``, ``pi_d`` and the critic of ``stage``, the critic starting at the rule's bound
    (no lower than the stage's floor, :func:`value_floor`)."""
    bound, floor = rule.initial_bound(problem), value_floor(problem, cfg, stage, rule)
    return StageNetworks(problem, stage_network(cfg, stage), bound if floor is None else max(bound, floor))


def make_loss(
    problem: Problem, cfg: DictConfig, stage: str, nets: StageNetworks, rule: TargetRule
) -> MaxMinDDPGLoss:
    """The max-min loss of ``stage`` on ``nets`` (``algo.critic``, the stage's discount, the
    candidates of its targets)."""
    return MaxMinDDPGLoss(
        nets.control,
        nets.disturbance,
        nets.critic,
        rule,
        problem,
        cfg.critic,
        stage_gamma(cfg, stage),
        loss_function=cfg.critic_loss.loss_function,
        corners=nets.config["corners"],
        disturbance_corners=int(cfg.stages[stage].disturbance_corners),
        target_steps=target_steps(cfg, stage),
        saturation_bound=cfg.optim.saturation_bound,
        value_floor=value_floor(problem, cfg, stage, rule),
    )


def make_optimizers(optim: DictConfig, fused: bool = True, **networks: nn.Module) -> dict:
    """One Adam per network: ``critic`` at ``optim.critic_lr``, every other (the actors) at
    ``optim.actor_lr``. ``fused``: one kernel per step instead of one per parameter (faster on CPU
    and CUDA; it rounds differently from torch's default Adam)."""
    return {
        name: torch.optim.Adam(
            net.parameters(), lr=optim.critic_lr if name == "critic" else optim.actor_lr, fused=fused
        )
        for name, net in networks.items()
    }


class Learner:
    """The max-min loss, its optimisers and target networks, and :meth:`update`.

    Args:
        loss: the stage's :class:`MaxMinDDPGLoss`.
        optimizers: :func:`make_optimizers` of its ``critic`` and of the actors it trains.
        tau: the soft-update rate of the target networks.
        optim: ``algo.optim`` (``actor_update_interval``, ``max_grad_norm``).
        compile: ``torch.compile`` the two loss computations (the backward passes and optimiser
            steps stay eager; benchmarks/training_throughput.py --compile).
        name: what a non-finite loss error names (``"stage H"``).
    """

    def __init__(
        self,
        loss: MaxMinDDPGLoss,
        optimizers: dict,
        tau: float,
        optim: DictConfig,
        compile: bool = False,
        name: str = "",
    ):
        self.loss, self.optimizers, self.name = loss, optimizers, name
        self.critic_optimizers = [optimizers["critic"]]
        self.actor_optimizers = [o for k, o in optimizers.items() if k != "critic"]
        self.soft_update = SoftUpdate(loss, tau=tau)
        self.actor_update_interval, self.max_grad_norm = int(optim.actor_update_interval), optim.max_grad_norm
        compiled = torch.compile if compile else (lambda fn: fn)
        self.loss_value, self.loss_actor = compiled(loss.loss_value), compiled(loss.loss_actor)

    def update(self, batch: TensorDictBase, index: int) -> dict:
        """Update number ``index`` (from 0) of the stage, on ``batch``; returns its losses."""
        # critic: regress W(x) on the stage's target y(x) = min(avoid, max(reach, disc(W'(x'))))
        loss_value, info = self.loss_value(batch)
        if not torch.isfinite(loss_value):
            raise FloatingPointError(f"{self.name}: non-finite critic loss at update {index}")
        self.step(self.critic_optimizers, loss_value)
        losses = {"loss_value": loss_value.detach(), **info}
        # actors, every k-th update: pi_u ascends and pi_d descends W(x, pi_u(x), pi_d(x))
        if index % self.actor_update_interval == 0:
            loss_actor = self.loss_actor(batch)
            self.step(self.actor_optimizers, loss_actor)
            losses["loss_actor"] = loss_actor.detach()
        # target networks: theta' <- tau theta + (1 - tau) theta'
        self.soft_update.step()
        return losses

    def step(self, optimizers: list, loss: torch.Tensor) -> None:
        """A gradient step of ``optimizers`` on ``loss``, each network's gradient norm clipped."""
        for o in optimizers:
            o.zero_grad(set_to_none=True)
        loss.backward()
        if self.max_grad_norm:
            for o in optimizers:
                params = [p for g in o.param_groups for p in g["params"]]
                torch.nn.utils.clip_grad_norm_(params, self.max_grad_norm, foreach=True)
        for o in optimizers:
            o.step()

    def load_optimizers(self, states: dict) -> None:
        """Adam's moments from ``states``; the configured learning rates stay."""
        for k, o in self.optimizers.items():
            rates = [group["lr"] for group in o.param_groups]
            o.load_state_dict(states[k])
            for group, rate in zip(o.param_groups, rates):
                group["lr"] = rate
