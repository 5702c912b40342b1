"""The ``best_response`` adversary: the control frozen, a fresh disturbance trained against it
with the project's max-min loss, data pipeline and update step, on the RAS task's own two stages
(:func:`train_best_response`)."""

from __future__ import annotations

import dataclasses

import torch
from tensordict.nn import TensorDictModule
from torch import nn

from envs import Problem

from ..data import make_collector, make_env, make_exploration_policy, make_replay_buffer, transitions
from ..learner import Learner, make_optimizers, stage_gamma
from ..loss import MaxMinDDPGLoss
from ..networks import CONTROL_ACTION, CONTROL_OBS, make_critic, make_disturbance_actor
from ..progress import bar as progress_bar
from ..targets import TargetRule, transform_hg
from .attack import Policy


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
