"""One stage (H, V or RA) of the two-step max-min DDPG (paper Algorithm 1): the parts from
their factories, and the loop

    repeat until the stage's budget of updates:
        collect   num_envs x T steps of the exploring policy (ras_torchrl.data)
        extend    the replay buffer with them
        updates_per_batch times:
            sample  a batch from the buffer
            update  the critic, the actors every k-th time, the target networks (ras_torchrl.learner)
            then the callbacks: evaluation, checkpoints, logging, progress (ras_torchrl.callbacks)

The stages differ only in the loss's target rule (:class:`~ras_torchrl.targets.TargetRule`).
"""

from __future__ import annotations

import dataclasses
import logging
import time
from pathlib import Path

import torch
from omegaconf import DictConfig
from tensordict import TensorDictBase

from envs import Problem

from .callbacks import Evaluator, out_of_patience, stage_callbacks
from .checkpoint import StageCheckpoint, load_buffer, load_checkpoint, save_buffer, stage_checkpoint_path
from .data import (
    make_collector,
    make_env,
    make_exploration_policy,
    make_replay_buffer,
    state_frames,
    transitions,
    uniform_states,
)
from .learner import Learner, make_loss, make_networks, make_optimizers, stage_gamma, stage_network
from .networks import StageNetworks
from .targets import TargetRule

log = logging.getLogger(__name__)

#: the most states of failed claims a stage keeps (``algo.stages.<S>.failure_share``)
FAILURE_POOL = 65536


def check_resumable(ckpt: dict, cfg: DictConfig, stage: str) -> None:
    """A stage's last checkpoint can be continued only with the networks it was trained with."""
    trained = StageNetworks.normalise(ckpt["network_config"])
    configured = StageNetworks.normalise(stage_network(cfg, stage))
    if trained != configured:
        raise ValueError(
            f"cannot resume stage {stage}: checkpoint networks {trained} differ from the configured "
            f"{configured}; set algo.network (or algo.stages.{stage}.network) to match, or use another "
            "hydra.run.dir"
        )


def fresh_states(algo_cfg, stage: str) -> tuple[int, int]:
    """How many states of each batch of ``stage`` are drawn fresh over the box
    (``uniform_fraction``; none for a Q critic, which learns from stored transitions only), and how
    many of those come from the states of failed claims (``failure_share``)."""
    stage_cfg = algo_cfg.stages[stage]
    share = stage_cfg.uniform_fraction if algo_cfg.critic == "value" else 0.0
    uniform = int(round(share * int(stage_cfg.batch_size)))
    return uniform, int(round(stage_cfg.failure_share * uniform))


class StageTrainer:
    """Trains one stage and keeps its checkpoints in ``run_dir/checkpoints/{stage}_{last,best}.pt``.

    Args:
        problem: the game.
        stage: ``"H"``, ``"V"`` or ``"RA"``.
        cfg: the ``algo`` config node (see ``conf/algo/ddpg.yaml``).
        run_dir: the run directory.
        h_value: stage V only: the frozen stage-H value labelling ``H_g`` in batch.
        evaluator: set-quality metrics, run every ``train.eval_interval`` updates.
        logger: a :class:`ras_torchrl.logger.RunLogger` or ``None``.
        resume: continue from ``{stage}_last.pt`` if it exists.
        provenance: plain data stored in the checkpoints (e.g. the stage-H checkpoint of stage V).
        progress: the ``progress_bar`` setting (``auto``: a bar on a terminal only).
        time_limit: seconds this session of the stage may train (its allotment of ``budget.minutes``,
            :mod:`ras_torchrl.budget`); ``None``: no limit.
    """

    def __init__(
        self,
        problem: Problem,
        stage: str,
        cfg: DictConfig,
        run_dir: Path,
        *,
        device: str = "cpu",
        seed: int = 0,
        h_value: torch.nn.Module | None = None,
        evaluator: Evaluator | None = None,
        logger=None,
        resume: bool = False,
        provenance: dict | None = None,
        progress="auto",
        time_limit: float | None = None,
    ):
        self.problem, self.stage, self.cfg = problem, stage, cfg
        self.run_dir, self.device = Path(run_dir), torch.device(device)
        self.provenance = dict(provenance or {})
        self.stage_cfg, col = cfg.stages[stage], cfg.collector
        self.total = int(self.stage_cfg.updates)  #: the stage's budget of updates
        #: the stage's discount, then ``retry_gammas``: the ones it goes on at after it stops
        self.discounts = [stage_gamma(cfg, stage), *map(float, self.stage_cfg.retry_gammas)]
        self.gamma = self.discounts[0]
        #: how many of ``retry_gammas`` it has gone on at, and the update the latest began
        self.retries, self.retry_start = 0, 0
        torch.manual_seed(seed)
        rule = TargetRule(stage, h_value, cfg.hg_threshold, cfg.reach_margin_form, cfg.reach_scale)
        self.nets = make_networks(problem, cfg, stage, rule).to(self.device)
        self.loss = make_loss(problem, cfg, stage, self.nets, rule).to(self.device)
        n = self.nets
        optimizers = make_optimizers(cfg.optim, critic=n.critic, control=n.control, disturbance=n.disturbance)
        self.learner = Learner(
            self.loss, optimizers, self.stage_cfg.tau, cfg.optim, compile=cfg.compile, name=f"stage {stage}"
        )
        self.env = make_env(
            problem,
            col.num_envs,
            self.stage_cfg.episode_steps,
            self.stage_cfg.target_fraction,
            self.device,
            seed,
        )
        self.policy = make_exploration_policy(self.env, self.nets.control, self.nets.disturbance, col.sigma)
        batch_size = int(self.stage_cfg.batch_size)
        if cfg.critic != "value" and self.stage_cfg.uniform_fraction:
            log.info("stage %s: algo.critic=q learns from replayed transitions only (no fresh states)", stage)
        #: states of each batch drawn fresh over the box, the rest replayed, and of those fresh
        #: states the ones drawn from ``failures`` (the states that the failed claims of the
        #: training scores visited, :meth:`add_failures`)
        self.uniform, self.n_failures = fresh_states(cfg, stage)
        #: ``uniform_pool > 1``: the online critic's value, which ranks the fresh draws
        self.boundary_value = self.nets.value() if self.stage_cfg.uniform_pool > 1 else None
        self.failures: torch.Tensor | None = None
        self.buffer = make_replay_buffer(cfg.replay_buffer.size, batch_size - self.uniform, self.device)
        self.callbacks = stage_callbacks(cfg.train, evaluator, logger, progress, time_limit)
        self.updates, self.frames, self.train_seconds = 0, 0, 0.0
        self.best_score, self.done = -float("inf"), False
        self.best_at = 0  #: the update of the best checkpoint (callbacks.BestCheckpoint)
        #: the stop rule's state (:class:`~ras_torchrl.callbacks.Convergence`)
        self.stop_reason: str | None = None
        self.converged: bool | None = None
        self.improved_at, self.reference_score, self.reference_iou = 0, -float("inf"), -float("inf")
        self.last_metrics: dict = {}
        self.best_metrics: dict = {}
        #: ``train.exact_resume``: the replay buffer and the collector's state go with ``last``
        self.exact_resume = bool(cfg.train.exact_resume)
        self.collector = None
        self.batch_updates = 0  #: updates done on the collector's latest batch
        self._clock = (time.perf_counter(), 0)  # (time, updates) when this session's rate starts
        self._resumed: StageCheckpoint | None = None  # RNG and collector states, for the collector
        path = stage_checkpoint_path(self.run_dir, stage)
        if resume and path.is_file():
            self._restore(load_checkpoint(path, problem, stage))
        elif resume:
            log.info(
                "stage %s: no checkpoint of it to resume in %s; it starts from update 0", stage, self.run_dir
            )

    # ----------------------------------------------------------------- the loop
    def train(self) -> dict:
        """Run (or finish) the stage; returns the metrics of its best checkpoint."""
        if self.updates >= self.total or (
            self.done and self.stop_reason == "patience" and self._still_done()
        ):
            log.info("stage %s already trained (%d updates, %s)", self.stage, self.updates, self.stop_reason)
            self.done = True
            return self.best_metrics
        if self.done and self.stop_reason == "time":  # it ended at its share of budget.minutes
            log.info(
                "stage %s already trained (%d updates, stopped by budget.minutes)", self.stage, self.updates
            )
            return self.best_metrics
        if not self.done and self.stop_reason == "patience" and not self._still_done():
            self.stop_reason = None  # stopped by patience, killed before the end: a larger patience goes on
        if self.done:  # resumed with a larger budget: train on (the best checkpoint so far stays)
            log.info("stage %s: continuing from %d to %d updates", self.stage, self.updates, self.total)
            self.done, self.stop_reason, self.converged = False, None, None
        per_batch, warmup = int(self.cfg.collector.updates_per_batch), self.cfg.collector.init_random_frames
        collector = self.collector = self._make_collector()
        start, seconds_before = time.perf_counter(), self.train_seconds
        self._clock = (start, self.updates)
        self.callbacks.on_train_start(self)
        try:
            batches = iter(collector)
            while self.updates < self.total and (self.stop_reason is None or self._retry()):
                if self.batch_updates == per_batch:  # collect: the latest batch has had its updates
                    data = next(batches)
                    self.buffer.extend(transitions(data, self.loss.rule.h_value))
                    self.frames += data.numel()
                    # no updates until the buffer holds the warm-up's transitions
                    self.batch_updates = 0 if len(self.buffer) >= warmup else per_batch
                    continue
                losses = self.learner.update(self.batch(), self.updates)
                self.updates += 1
                self.batch_updates += 1
                self.train_seconds = seconds_before + time.perf_counter() - start
                self.callbacks.on_update(self, losses)
        finally:
            collector.shutdown()
            self.collector = None
            self.callbacks.close(self)
        self.done = True
        self.callbacks.on_train_end(self)
        return self.best_metrics

    def last_update(self) -> bool:
        """Whether the update just made is the stage's last (its budget of updates, or its time)."""
        return self.updates >= self.total or self.stop_reason == "time"

    def _retry(self) -> bool:
        """``algo.stages.<S>.retry_gammas``: a stage the rule stopped goes on at the next discount,
        from its best checkpoint, with its full patience, if the last discount it ran at was its
        first or improved it. A discount that learns slow reaches (a reach after ``t`` steps is
        worth ``gamma^t g``) can be one at which the critic's errors grow instead (they decay by
        ``1 - gamma`` per backup); the best checkpoint keeps the better of the two."""
        if self.stop_reason != "patience" or self.retries + 1 >= len(self.discounts):
            return False
        if self.retries and self.improved_at <= self.retry_start:
            return False
        best = StageCheckpoint.from_payload(
            load_checkpoint(stage_checkpoint_path(self.run_dir, self.stage, "best"), self.problem, self.stage)
        )
        self._load_networks(best)
        self.retries += 1
        self._set_gamma()
        self.retry_start = self.updates  # its patience counts from here (patience_start)
        self.stop_reason = None
        log.info(
            "stage %s: stopped at gamma %g; goes on at gamma %g from its best checkpoint (update %d)",
            self.stage,
            self.discounts[self.retries - 1],
            self.gamma,
            best.updates,
        )
        self.save("last")
        return True

    def _set_gamma(self) -> None:
        self.gamma = self.discounts[self.retries]
        self.loss.gamma.fill_(self.gamma)

    def patience_start(self) -> int:
        """The update the stop rule's patience counts from: the last improvement, or the start of
        the latest retry discount if that is later."""
        return max(self.improved_at, self.retry_start)

    def _still_done(self) -> bool:
        """A stage stopped by ``train.stop.patience`` stays stopped unless the patience is now
        larger (or off)."""
        return out_of_patience(
            self.cfg.train.stop, self.cfg.train.eval_interval, self.updates, self.patience_start()
        )

    def batch(self) -> TensorDictBase:
        """One update's batch: ``batch_size`` transitions from the replay buffer, or with
        ``uniform_fraction`` that share of fresh states and the rest replayed (the keys the value
        critic's loss reads). The fresh states are uniform (:func:`uniform_states`), but for
        ``failure_share`` of them drawn from ``failures`` once it holds any: where the stage's
        value claimed what its policy did not do, so that the targets there correct the claim (the
        rest points a 50-step episode rarely reaches)."""
        batch = self.buffer.sample().to(self.device)
        if not self.uniform:
            return batch
        n_failures = self.n_failures if self.failures is not None else 0
        h_value = self.loss.rule.h_value
        fresh = uniform_states(
            self.problem,
            self.uniform - n_failures,
            h_value,
            self.device,
            self.boundary_value,
            int(self.stage_cfg.uniform_pool),
        )
        parts = [batch.select(*fresh.keys(True, True)), fresh]
        if n_failures:
            drawn = torch.randint(len(self.failures), (n_failures,), device=self.failures.device)
            parts.append(state_frames(self.problem, self.failures[drawn].to(self.device), h_value))
        return torch.cat(parts)

    def add_failures(self, states: torch.Tensor | None) -> None:
        """A training score's failed claims (``None``: it fed none): ``failures`` gathers those of
        every score that fed any, the newest ``FAILURE_POOL`` states, so a rest point stays in the
        batches after the set has shrunk back from it (the policies keep finding new ones, and the
        set grows back in where one is dropped). Their targets are the Bellman targets wherever
        they lie."""
        if states is None or not self.n_failures:
            return
        pool = states if self.failures is None else torch.cat([states, self.failures])
        self.failures = pool[:FAILURE_POOL]

    def rate(self) -> float:
        """Updates per second in this session (since :meth:`train` started or resumed)."""
        start, updates = self._clock
        return (self.updates - updates) / max(time.perf_counter() - start, 1e-9)

    def _make_collector(self):
        """The collector; on a resume, the checkpoint's RNG states (after the collector's first
        reset) and, with an exact resume, the collector's state and its envs' in-flight states."""
        record, self._resumed = self._resumed, None
        exact = record is not None and record.in_flight is not None
        if exact:
            self.env.resume(record.in_flight)  # the collector's first reset gives them back
        col = self.cfg.collector
        collector = make_collector(
            self.env, self.policy, col.frames_per_batch, col.init_random_frames, self.device
        )
        self.batch_updates = int(col.updates_per_batch)  # none yet: collect first
        if record is not None:
            torch.set_rng_state(record.torch_rng)
            self.env.rng.set_state(record.env_rng)
        if exact:
            collector.load_state_dict(record.collector_state, strict=False)
            self.batch_updates = record.batch_updates  # an exact resume first finishes that batch
        return collector

    # ----------------------------------------------------------------- checkpoints
    def checkpoint(self) -> StageCheckpoint:
        """The stage's state now, as a checkpoint record."""
        collector_state = in_flight = None
        if self.exact_resume and self.collector is not None:
            collector_state, in_flight = self.collector.state_dict(), self.env.in_flight()
            collector_state.pop("policy_state_dict", None)  # the networks are saved already
        return StageCheckpoint(
            stage=self.stage,
            problem=self.problem.describe(),
            network_config=self.nets.config,
            networks=self.nets.state_dict(),
            loss=self.loss.state_dict(),
            optimizers={k: o.state_dict() for k, o in self.learner.optimizers.items()},
            hg_threshold=float(self.cfg.hg_threshold),
            torch_rng=torch.get_rng_state(),
            env_rng=self.env.rng.get_state(),
            gamma=self.gamma,
            updates=self.updates,
            frames=self.frames,
            train_seconds=self.train_seconds,
            best_score=self.best_score,
            best_at=self.best_at,
            done=self.done,
            metrics=self.last_metrics,
            best_metrics=self.best_metrics,
            provenance=self.provenance,
            collector_state=collector_state,
            in_flight=in_flight,
            batch_updates=self.batch_updates,
            stop_reason=self.stop_reason,
            converged=self.converged,
            improved_at=self.improved_at,
            reference_score=self.reference_score,
            reference_iou=self.reference_iou,
            retries=self.retries,
            retry_start=self.retry_start,
            failures=self.failures,
        )

    def save(self, which: str = "last") -> Path:
        """``<stage>_<which>.pt``; with an exact resume, the last one's replay buffer too."""
        path = stage_checkpoint_path(self.run_dir, self.stage, which)
        if which == "last" and self.exact_resume:
            save_buffer(self.buffer, self._buffer_dir(), self.updates)
        self.checkpoint().save(path)
        return path

    def _load_networks(self, record: StageCheckpoint) -> None:
        """The online and target networks and their optimizers' states from ``record``."""
        self.loss.load_state_dict(record.loss)
        self.learner.load_optimizers(record.optimizers)

    def _buffer_dir(self) -> Path:
        return stage_checkpoint_path(self.run_dir, self.stage, "buffer").with_suffix("")

    def _restore(self, payload: dict) -> None:
        check_resumable(payload, self.cfg, self.stage)
        record = StageCheckpoint.from_payload(payload)
        self._load_networks(record)
        self.updates, self.frames, self.train_seconds = record.updates, record.frames, record.train_seconds
        self.best_score, self.best_at, self.done = record.best_score, record.best_at, record.done
        self.last_metrics, self.best_metrics = record.metrics, record.best_metrics
        self.stop_reason, self.converged = record.stop_reason, record.converged
        self.improved_at, self.reference_score = record.improved_at, record.reference_score
        self.reference_iou = record.reference_iou
        if record.retries >= len(self.discounts):
            raise ValueError(
                f"cannot resume stage {self.stage}: its checkpoint went on at {record.retries} "
                f"discount(s) after gamma {self.discounts[0]}, more than "
                f"algo.stages.{self.stage}.retry_gammas holds ({self.discounts[1:]}); set it back, or "
                "use another hydra.run.dir"
            )
        self.retries, self.retry_start = record.retries, record.retry_start
        self.failures = record.failures
        self._set_gamma()
        loaded = self.exact_resume and load_buffer(self.buffer, self._buffer_dir(), self.updates)
        if self.exact_resume and not loaded:
            log.warning(
                "stage %s: no replay buffer saved with update %d; it is refilled", self.stage, self.updates
            )
        if not loaded:  # a refilled buffer: the collector starts afresh
            record = dataclasses.replace(record, collector_state=None, in_flight=None)
        self._resumed = record
        log.info("stage %s: resumed at update %d", self.stage, self.updates)
