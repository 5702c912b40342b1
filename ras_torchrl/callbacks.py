"""What runs around a stage's update loop (BenchMARL's callbacks): evaluation, checkpoints,
logging and progress. :class:`~ras_torchrl.trainer.StageTrainer` calls the hooks of its
:class:`CallbackList` in order; each callback reads and updates the trainer's counters and scores.

- :class:`Evaluation`: the set-quality metrics every ``train.eval_interval`` updates and at the last
  (their ``score``, higher is better, picks the best checkpoint).
- :class:`BestCheckpoint`: ``<stage>_best.pt`` whenever the score beats the best so far.
- :class:`LastCheckpoint`: ``<stage>_last.pt`` every ``train.checkpoint_interval`` updates and at
  the end (``done``).
- :class:`Logging`: the losses, ``frames`` and ``updates_per_second`` every ``train.log_interval``
  updates, and every evaluation's metrics (``eval/<name>``), through the run's logger.
- :class:`Progress`: the tqdm bar, and a log line per evaluation (the bar is off where the logs are
  not a terminal).
- :class:`Convergence`: ends a stage whose score has stopped improving (``train.stop``), and says
  at the end whether a stage that ran to its budget had.
- :class:`TimeLimit`: ends a stage at its allotment of ``budget.minutes`` (:mod:`ras_torchrl.budget`).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

import torch
from omegaconf import DictConfig

from .checkpoint import stage_checkpoint_path
from .networks import StageNetworks
from .progress import bar as progress_bar

log = logging.getLogger(__name__)

#: ``evaluator(nets) -> metrics``; ``metrics["score"]`` (higher is better) picks the best checkpoint
Evaluator = Callable[[StageNetworks], dict]


class Callback:
    """The hooks, each a no-op here; ``trainer`` is the :class:`~ras_torchrl.trainer.StageTrainer`."""

    def on_train_start(self, trainer) -> None:
        """Before the first update of this session."""

    def on_update(self, trainer, losses: dict) -> None:
        """After each update (``trainer.updates`` counts it already)."""

    def on_evaluate(self, trainer, metrics: dict) -> None:
        """After each evaluation."""

    def on_train_end(self, trainer) -> None:
        """The stage reached its budget (``trainer.done``)."""

    def close(self, trainer) -> None:
        """After the loop, finished or not."""


class CallbackList(Callback):
    """Callbacks called in the order given."""

    def __init__(self, callbacks: list[Callback]):
        self.callbacks = list(callbacks)

    def on_train_start(self, trainer) -> None:
        for c in self.callbacks:
            c.on_train_start(trainer)

    def on_update(self, trainer, losses: dict) -> None:
        for c in self.callbacks:
            c.on_update(trainer, losses)

    def on_evaluate(self, trainer, metrics: dict) -> None:
        for c in self.callbacks:
            c.on_evaluate(trainer, metrics)

    def on_train_end(self, trainer) -> None:
        for c in self.callbacks:
            c.on_train_end(trainer)

    def close(self, trainer) -> None:
        for c in self.callbacks:
            c.close(trainer)


class Evaluation(Callback):
    """``evaluator(nets)`` every ``interval`` updates and at the last, with the discount the stage
    trains at (``gamma``): ``trainer.last_metrics`` and the states of its failed rollouts
    (``trainer.add_failures``, where the evaluator keeps them), then every callback's
    :meth:`~Callback.on_evaluate`."""

    def __init__(self, evaluator: Evaluator, interval: int):
        self.evaluator, self.interval = evaluator, int(interval)

    def on_update(self, trainer, losses: dict) -> None:
        if trainer.updates % self.interval and not trainer.last_update():
            return
        trainer.nets.eval()
        with torch.no_grad():
            metrics = {**self.evaluator(trainer.nets), "gamma": trainer.gamma}
        trainer.nets.train()
        trainer.last_metrics = metrics
        trainer.add_failures(getattr(self.evaluator, "failures", None))
        trainer.callbacks.on_evaluate(trainer, metrics)


def warmed_up(trainer, min_updates: int, since: int) -> bool:
    """Whether this evaluation is the first one at or after ``min_updates`` (the stop rule's
    warm-up) for a record last set at update ``since``. A checkpoint from the warm-up has played
    little of the game: its score against the learned disturbance says little of how it holds
    against a stronger one, so it is no bound to beat, and the first evaluation after the warm-up
    replaces it."""
    return since < min_updates <= trainer.updates


class BestCheckpoint(Callback):
    """``<stage>_best.pt`` at each evaluation whose score beats ``trainer.best_score`` (kept at
    ``trainer.best_at``), and at the first evaluation after the warm-up of ``min_updates`` updates
    whatever its score (:func:`warmed_up`); at the end, the last state if no evaluation ever
    scored."""

    def __init__(self, min_updates: int = 0):
        self.min_updates = int(min_updates)

    def on_evaluate(self, trainer, metrics: dict) -> None:
        score = metrics.get("score")
        if score is None:
            return
        if score > trainer.best_score or warmed_up(trainer, self.min_updates, trainer.best_at):
            trainer.best_score, trainer.best_metrics, trainer.best_at = score, metrics, trainer.updates
            trainer.save("best")

    def on_train_end(self, trainer) -> None:
        if not stage_checkpoint_path(trainer.run_dir, trainer.stage, "best").is_file():
            trainer.best_metrics, trainer.best_at = trainer.last_metrics, trainer.updates
            trainer.save("best")


class LastCheckpoint(Callback):
    """``<stage>_last.pt`` every ``interval`` updates before the last, and at the end."""

    def __init__(self, interval: int):
        self.interval = int(interval)

    def on_update(self, trainer, losses: dict) -> None:
        if not trainer.last_update() and trainer.updates % self.interval == 0:
            trainer.save("last")

    def on_train_end(self, trainer) -> None:
        trainer.save("last")


class Logging(Callback):
    """Scalars through ``logger.log_scalars(stage, scalars, update)``
    (a :class:`~ras_torchrl.logger.RunLogger`): the losses, ``frames`` and ``updates_per_second``
    every ``interval`` updates, and each evaluation's metrics as ``eval/<name>``."""

    def __init__(self, logger, interval: int):
        self.logger, self.interval = logger, int(interval)

    def on_update(self, trainer, losses: dict) -> None:
        if trainer.updates % self.interval == 0:
            scalars = {k: v.item() for k, v in losses.items()}
            scalars.update(frames=trainer.frames, updates_per_second=trainer.rate())
            self.logger.log_scalars(trainer.stage, scalars, trainer.updates)

    def on_evaluate(self, trainer, metrics: dict) -> None:
        self.logger.log_scalars(trainer.stage, {f"eval/{k}": v for k, v in metrics.items()}, trainer.updates)


def out_of_patience(stop, interval: int, updates: int, improved_at: int) -> bool:
    """The stop rule of ``algo.train.stop``: ``stop.patience`` evaluations (one per ``interval``
    updates) since the last improvement, and at least ``stop.min_updates`` updates."""
    return (
        stop.patience is not None
        and updates >= stop.min_updates
        and updates - improved_at >= stop.patience * interval
    )


class Convergence(Callback):
    """A stage that stops when it is done (``algo.train.stop``).

    An evaluation improves on the stage when its score beats the score of the last improvement by
    more than ``tolerance``, or, with a grid, when the set's IoU with the grid's (``*_iou_vs_grid``)
    beats the IoU of its own last improvement so: the score is that IoU times the precision of the
    claims, and the precision can fall for a while as the policies settle behind a set that still
    grows. The first evaluation at or after ``min_updates`` (the warm-up) is an improvement whatever
    its score (:func:`warmed_up`). After ``patience`` evaluations without one, the stage ends
    (``trainer.stop_reason = "patience"``); ``patience=None`` runs it to its budget of updates.
    At the end, a stage is converged if it stopped that way, or if its last improvement is at least
    ``patience`` (else 3) evaluations old; one that reached its budget (or its time, ``"time"``)
    still improving gets a warning (``trainer.converged = False``).
    """

    def __init__(self, patience: int | None, tolerance: float, interval: int, min_updates: int = 0):
        self.patience, self.tolerance, self.interval = patience, float(tolerance), int(interval)
        self.min_updates = int(min_updates)

    def on_evaluate(self, trainer, metrics: dict) -> None:
        score = metrics.get("score")
        if score is None:
            return
        iou = next((v for k, v in metrics.items() if k.endswith("_iou_vs_grid")), None)
        if warmed_up(trainer, self.min_updates, trainer.improved_at):  # the warm-up's scores are no bound
            trainer.reference_score = trainer.reference_iou = -float("inf")
        if score > trainer.reference_score + self.tolerance:
            trainer.reference_score, trainer.improved_at = score, trainer.updates
        if iou is not None and iou > trainer.reference_iou + self.tolerance:
            trainer.reference_iou, trainer.improved_at = iou, trainer.updates
        if trainer.stop_reason is not None:  # e.g. its time is up (TimeLimit)
            return
        if out_of_patience(self, self.interval, trainer.updates, trainer.patience_start()):
            trainer.stop_reason = "patience"
            log.info(
                "stage %s: stopped at update %d: no improvement above %.3g in its last %d evaluations",
                trainer.stage,
                trainer.updates,
                self.tolerance,
                self.patience,
            )

    def on_train_end(self, trainer) -> None:
        trainer.stop_reason = trainer.stop_reason or "budget"
        window = (self.patience or 3) * self.interval
        trainer.converged = (
            trainer.stop_reason == "patience" or trainer.updates - trainer.improved_at >= window
        )
        if trainer.converged:
            return
        if trainer.stop_reason == "time":
            log.warning(
                "stage %s stopped at its share of budget.minutes after %d updates while its score was "
                "still improving (last improvement at update %d): it has not converged; a larger "
                "budget.minutes may give a better set",
                trainer.stage,
                trainer.updates,
                trainer.improved_at,
            )
            return
        log.warning(
            "stage %s reached its budget of %d updates while its score was still improving (last "
            "improvement at update %d): it has not converged; a larger algo.stages.%s.updates "
            "(or algo.train.stop.patience) may give a better set",
            trainer.stage,
            trainer.total,
            trainer.improved_at,
            trainer.stage,
        )


class TimeLimit(Callback):
    """Ends the stage once this session of it has run ``seconds`` (its allotment of
    ``budget.minutes``): ``trainer.stop_reason = "time"``, and the update it stops at is evaluated."""

    def __init__(self, seconds: float):
        self.seconds, self.start = float(seconds), None

    def on_train_start(self, trainer) -> None:
        self.start = time.perf_counter()

    def on_update(self, trainer, losses: dict) -> None:
        if trainer.stop_reason is None and time.perf_counter() - self.start >= self.seconds:
            trainer.stop_reason = "time"
            log.info(
                "stage %s: stopped at update %d, at its %.0f s of budget.minutes",
                trainer.stage,
                trainer.updates,
                self.seconds,
            )


class Progress(Callback):
    """The tqdm bar of the ``progress_bar`` setting (the losses beside it every ``interval``
    updates), and a log line per evaluation: update, updates per second, score, time left."""

    def __init__(self, setting, interval: int):
        self.setting, self.interval, self.bar = setting, int(interval), None

    def on_train_start(self, trainer) -> None:
        desc = f"stage {trainer.stage}"
        self.bar = progress_bar(self.setting, total=trainer.total, initial=trainer.updates, desc=desc)

    def on_update(self, trainer, losses: dict) -> None:
        self.bar.update(1)
        if trainer.updates % self.interval == 0:
            self.bar.set_postfix({k: f"{v.item():.3g}" for k, v in losses.items() if k.startswith("loss")})

    def on_evaluate(self, trainer, metrics: dict) -> None:
        rate, score = trainer.rate(), metrics.get("score")
        left = (trainer.total - trainer.updates) / rate if rate > 0 else float("nan")
        log.info(
            "stage %s: update %d/%d, %.1f upd/s, score %s (best %.4g), %s left",
            trainer.stage,
            trainer.updates,
            trainer.total,
            rate,
            "n/a" if score is None else f"{score:.4g}",
            trainer.best_score,
            f"{left / 60:.1f} min" if left == left else "?",
        )

    def close(self, trainer) -> None:
        self.bar.close()


def stage_callbacks(
    train: DictConfig, evaluator: Evaluator | None, logger, progress, time_limit: float | None = None
) -> CallbackList:
    """A stage's callbacks from ``algo.train``, in the order they run: logging (with a ``logger``),
    the time limit (with ``time_limit`` seconds), evaluation and convergence (with an
    ``evaluator``), the last and best checkpoints, progress. So the update a time limit stops at is
    evaluated, a last checkpoint holds the evaluation of its update and its stop, the log line the
    best score it may have set, and the final last checkpoint is written before the best one it may
    stand in for."""
    return CallbackList(
        [
            *([Logging(logger, train.log_interval)] if logger is not None else []),
            *([TimeLimit(time_limit)] if time_limit is not None else []),
            *([Evaluation(evaluator, train.eval_interval)] if evaluator is not None else []),
            *(
                [
                    Convergence(
                        train.stop.patience, train.stop.tolerance, train.eval_interval, train.stop.min_updates
                    )
                ]
                if evaluator
                else []
            ),
            LastCheckpoint(train.checkpoint_interval),
            BestCheckpoint(train.stop.min_updates),
            Progress(progress, train.log_interval),
        ]
    )
