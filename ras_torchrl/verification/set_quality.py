"""The score of a stage's learned set while it trains (it picks the best checkpoint).

On 2-D and 3-D problems the IoU with the tabular (grid) set times the precision of the set's
claims under rollouts of its policy; otherwise the net verified fraction of the predicted set
against batched rollouts (states it claims correctly minus states it claims wrongly).
"""

from __future__ import annotations

import torch

from envs import Problem

from ..data import sample_where
from ..networks import StageNetworks
from ..policy import SwitchingPolicy
from ..rollout import ras_task_success, reached_target, rollout
from ..stages import stage as stage_record
from ..targets import transform_hg

#: the least share of its claimed starts from which a learned set's policy must keep the claim for
#: the set to be trusted: the evaluation warns below it (:func:`ras_torchrl.report.precision_warning`),
#: and a training score whose claims fail more often feeds its failures to the batches
TRUSTED_SUCCESS = 0.95
#: how many states of a score's failed rollouts a stage that draws on them keeps
#: (``algo.stages.<S>.failure_share > 0``; :attr:`SetEvaluator.failures`)
MAX_FAILURES = 8192


# ----------------------------------------------------------------- helpers
def nets_device(nets: StageNetworks) -> torch.device:
    return next(nets.parameters()).device


def balanced_accuracy(pred: torch.Tensor, outcome: torch.Tensor) -> float:
    """Mean of the recalls of the outcome classes present in the sample."""
    recalls = [
        float((pred[outcome == cls] == cls).float().mean()) for cls in (True, False) if (outcome == cls).any()
    ]
    return sum(recalls) / len(recalls)


def net_verified_fraction(pred: torch.Tensor, outcome: torch.Tensor) -> float:
    """``(TP - FP) / n``: the share of sampled states the learned set claims correctly, minus the
    share it claims wrongly. 0 for an empty set; unlike the balanced accuracy, it cannot be
    maximised by an empty set while the policy still fails everywhere."""
    return float(((pred & outcome).float().sum() - (pred & ~outcome).float().sum()) / len(pred))


# ----------------------------------------------------------------- per-stage set quality
class SetEvaluator:
    """Score of a stage's learned set while training.

    Without a grid: the net verified fraction of uniform starts (rollouts; :func:`net_verified_fraction`).
    With a grid (2-D and 3-D problems): the IoU of the learned set with the grid's, times the
    precision of its claims, the share of starts drawn inside the learned set from which the
    stage's policy keeps the claim (stays in ``T ∩ C``, does the RAS task, reaches ``T``): a set
    that matches the grid while its policy fails from its states scores low.

    Args:
        problem: the game.
        stage: ``"H"``, ``"V"`` or ``"RA"``.
        hg_threshold: kernel threshold of ``H_g`` (stages H and V).
        reference: a tabular solution (2-D and 3-D problems).
        h_nets: stage V: the stage-H networks (for ``pi_RAS``).
        n_states, steps: rollout sample size and horizon.
        max_failures: how many states of the failed rollouts :attr:`failures` keeps (0: none, and
            no work spent on them).

    After each call, :attr:`failures` holds states (``(N, n)``, inside the constraint set) that the
    rollouts whose claim failed visited, where more than ``1 - TRUSTED_SUCCESS`` of the claims
    failed (``None`` otherwise): where the stage's value claims what its policy does not do, e.g.
    the rest point a policy stalls at while its value is still positive. The trainer draws part of
    its fresh states from them (``algo.stages.<S>.failure_share``); a set whose claims hold, but
    for a few starts at its boundary, feeds none.
    """

    def __init__(
        self,
        problem: Problem,
        stage: str,
        hg_threshold: float,
        reference=None,
        h_nets: StageNetworks | None = None,
        n_states: int = 1000,
        steps: int = 200,
        seed: int = 0,
        max_failures: int = 0,
    ):
        self.problem, self.stage, self.hg_threshold = problem, stage_record(stage), float(hg_threshold)
        self.reference, self.h_nets = reference, h_nets
        self.n_states, self.steps, self.seed = n_states, steps, seed
        self.max_failures = int(max_failures)
        self.failures: torch.Tensor | None = None

    def predicted(self, nets: StageNetworks, x: torch.Tensor) -> torch.Tensor:
        w = nets.value()(x).squeeze(-1)
        if self.stage.kernel:
            return transform_hg(w, self.problem.target_margin(x), self.hg_threshold) > 0
        return w > 0

    def outcome(self, nets: StageNetworks, x0: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Whether the stage's policy keeps the stage's claim from each start ``x0``, against the
        learned disturbance (H stays in ``T ∩ C`` every step, V (``pi_RAS``) does the RAS task,
        RA reaches ``T`` safely), and the rollouts' states ``(steps + 1, B, n)``."""
        p = self.problem
        control = nets.control_policy
        if self.stage.reach == "H_g":
            control = SwitchingPolicy(p, self.h_nets, nets, self.hg_threshold)
        states = rollout(p, x0, control, nets.disturbance_policy, self.steps)
        if self.stage.kernel:
            return ras_task_success(p, states, min_stay=self.steps + 1), states
        return (ras_task_success if self.stage.reach == "H_g" else reached_target)(p, states), states

    def keep_failures(
        self, states: torch.Tensor, failed: torch.Tensor, claimed: int, gen: torch.Generator
    ) -> None:
        """:attr:`failures`: up to ``max_failures`` of the states inside the constraint set that
        the rollouts marked ``failed`` (``(B,)``) visited, drawn uniformly, if more than
        ``1 - TRUSTED_SUCCESS`` of the ``claimed`` starts failed (else ``None``)."""
        self.failures = None
        if not self.max_failures or int(failed.sum()) <= (1 - TRUSTED_SUCCESS) * claimed:
            return
        x = states[:, failed].reshape(-1, states.shape[-1])
        x = x[self.problem.safety_margin(x) > 0]
        if len(x) > self.max_failures:
            x = x[torch.randperm(len(x), generator=gen, device=gen.device)[: self.max_failures].to(x.device)]
        self.failures = x if len(x) else None

    def __call__(self, nets: StageNetworks) -> dict:
        name = self.stage.prefix
        gen = torch.Generator().manual_seed(self.seed)
        p, device = self.problem, nets_device(nets)
        if self.reference is not None:
            nodes = self.reference.grid.points()
            pred = self.predicted(nets, nodes)
            true = getattr(self.reference, self.stage.grid_set)
            iou = float((pred & true).sum() / (pred | true).sum().clamp(min=1))
            claimed = lambda x: self.predicted(nets, x)  # noqa: E731
            x0 = sample_where(p, claimed, self.n_states, gen, device, what=f"the learned {name.upper()} set")
            precision, self.failures = 0.0, None
            if len(x0):
                success, states = self.outcome(nets, x0)
                self.keep_failures(states, ~success, len(x0), gen)
                precision = float(success.float().mean())
            return {
                "score": iou * precision,
                f"{name}_iou_vs_grid": iou,
                f"{name}_precision": precision,
                f"{name}_volume": self.reference.grid.volume(pred),
            }
        if self.stage.kernel:
            x0 = sample_where(p, lambda x: p.target_margin(x) > 0, self.n_states, gen, what="T")
        else:
            x0 = p.sample(self.n_states, generator=gen)
        x0 = x0.to(device)
        outcome, states = self.outcome(nets, x0)
        pred = self.predicted(nets, x0)
        self.keep_failures(states, pred & ~outcome, int(pred.sum()), gen)
        return {
            "score": net_verified_fraction(pred, outcome),
            f"{name}_balanced_accuracy": balanced_accuracy(pred, outcome),
            f"{name}_precision": float(outcome[pred].float().mean()) if pred.any() else 0.0,
            f"{name}_predicted_fraction": float(pred.float().mean()),
        }
