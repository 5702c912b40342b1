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
from collections.abc import Callable

import torch

from envs import Problem

from .attack import Attack, Policy, bang_bang, play, sampled_worst_case
from .best_response import BestResponseSettings, train_best_response
from .falsifier import GradientSettings, gradient_falsify

#: adversaries of ``eval.adversaries``, run besides the learned stage-V disturbance
ADVERSARIES = ("bang_bang", "worst_case", "best_response", "gradient")


def check_adversaries(names, key: str = "adversaries") -> None:
    """A ``ValueError`` naming the entries of ``names`` that are not in :data:`ADVERSARIES`."""
    unknown = set(names) - set(ADVERSARIES)
    if unknown:
        raise ValueError(f"unknown {key} {sorted(unknown)}; valid: {', '.join(ADVERSARIES)}")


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
