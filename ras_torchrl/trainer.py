"""Training loop of one stage (H, V or RA): collect, extend, sample, update, soft-update, log,
evaluate, checkpoint. The stage only changes the loss's target rule."""

from __future__ import annotations

import json
import logging
import shutil
import time
from collections.abc import Callable
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDict
from torchrl.objectives import SoftUpdate

from envs import Problem

from .checkpoint import load_checkpoint, save_checkpoint, stage_checkpoint_path, write_json
from .data import make_collector, make_env, make_exploration_policy, make_replay_buffer, transitions
from .loss import MaxMinDDPGLoss
from .networks import StageNetworks
from .progress import bar as progress_bar
from .targets import TargetRule

log = logging.getLogger(__name__)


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


def stage_network(cfg: DictConfig, stage: str) -> dict:
    """The network config of ``stage``: ``algo.network`` with the non-null keys of
    ``algo.stages.<stage>.network`` on top (the authors' code, too, sizes each stage's networks)."""
    override = OmegaConf.to_container(cfg.stages[stage].get("network") or {})
    mine = {k: v for k, v in override.items() if v is not None}
    return {"critic": cfg.critic, **OmegaConf.to_container(cfg.network), **mine}


#: ``evaluator(nets) -> metrics``; ``metrics["score"]`` (higher is better) picks the best checkpoint
Evaluator = Callable[[StageNetworks], dict]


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
    ):
        self.problem, self.stage, self.cfg = problem, stage, cfg
        self.run_dir, self.device = Path(run_dir), torch.device(device)
        self.evaluator, self.logger, self.progress = evaluator, logger, progress
        self._clock = (time.perf_counter(), 0)  # (time, updates) when this session's rate starts
        self.provenance = dict(provenance or {})
        self.stage_cfg = cfg.stages[stage]
        #: the stage's discount: ``stages.<stage>.gamma``, else ``algo.gamma``
        self.gamma = float(self.stage_cfg.get("gamma") or cfg.gamma)
        torch.manual_seed(seed)
        rule = TargetRule(stage, h_value, cfg.hg_threshold, cfg.reach_margin_form, cfg.reach_scale)
        self.nets = StageNetworks(problem, stage_network(cfg, stage), rule.initial_bound(problem))
        self.nets.to(self.device)
        self.loss = MaxMinDDPGLoss(
            self.nets.control,
            self.nets.disturbance,
            self.nets.critic,
            rule,
            problem,
            cfg.critic,
            self.gamma,
            loss_function=cfg.critic_loss.loss_function,
        ).to(self.device)
        self.target_updater = SoftUpdate(self.loss, tau=self.stage_cfg.tau)
        # torch.compile of the two loss computations (the backward passes and optimiser steps
        # stay eager); off by default: see benchmarks/training_throughput.py --compile
        compiled = torch.compile if cfg.compile else (lambda fn: fn)
        self._loss_value, self._loss_actor = compiled(self.loss.loss_value), compiled(self.loss.loss_actor)
        opt = cfg.optim
        # fused Adam: one kernel per step instead of one per parameter (faster on CPU and CUDA)
        self.optimizers = {
            "critic": torch.optim.Adam(self.nets.critic.parameters(), lr=opt.critic_lr, fused=True),
            "control": torch.optim.Adam(self.nets.control.parameters(), lr=opt.actor_lr, fused=True),
            "disturbance": torch.optim.Adam(self.nets.disturbance.parameters(), lr=opt.actor_lr, fused=True),
        }
        col = cfg.collector
        self.env = make_env(
            problem,
            col.num_envs,
            self.stage_cfg.episode_steps,
            self.stage_cfg.target_fraction,
            self.device,
            seed,
        )
        self.policy = make_exploration_policy(self.env, self.nets.control, self.nets.disturbance, col.sigma)
        self.buffer = make_replay_buffer(cfg.replay_buffer.size, self.stage_cfg.batch_size, self.device)
        self.updates, self.frames, self.train_seconds = 0, 0, 0.0
        self.best_score, self.done = -float("inf"), False
        self.last_metrics: dict = {}
        self.best_metrics: dict = {}
        #: ``train.exact_resume``: the replay buffer and the collector's state go with ``last``
        self.exact_resume = bool(cfg.train.exact_resume)
        self.collector = None
        self.batch_updates = 0  # updates done on the collector's latest batch
        self._resumed: dict | None = None  # RNG and collector state, applied once the collector exists
        if resume and stage_checkpoint_path(self.run_dir, stage).is_file():
            self._restore(load_checkpoint(stage_checkpoint_path(self.run_dir, stage), problem, stage))
        elif resume:
            log.info(
                "stage %s: no checkpoint of it to resume in %s; it starts from update 0", stage, self.run_dir
            )

    # ----------------------------------------------------------------- checkpoints
    def _payload(self) -> dict:
        return {
            "stage": self.stage,
            "problem": self.problem.describe(),
            "network_config": self.nets.config,
            "networks": self.nets.state_dict(),
            "loss": self.loss.state_dict(),
            "optimizers": {k: o.state_dict() for k, o in self.optimizers.items()},
            "counters": {"updates": self.updates, "frames": self.frames, "train_seconds": self.train_seconds},
            "best_score": self.best_score,
            "done": self.done,
            "metrics": self.last_metrics,
            "best_metrics": self.best_metrics,
            "rng": {"torch": torch.get_rng_state(), "env": self.env.rng.get_state()},
            "batch_updates": self.batch_updates,
            "collector": self._collector_state(),
            "hg_threshold": float(self.cfg.hg_threshold),
            "gamma": self.gamma,
            "provenance": self.provenance,
        }

    def _restore(self, ckpt: dict) -> None:
        check_resumable(ckpt, self.cfg, self.stage)
        # the online and target networks; entries of older versions (the averaged weights of
        # algo.weight_average) are not read
        self.loss.load_state_dict(ckpt["loss"])
        for k, o in self.optimizers.items():
            lr = [group["lr"] for group in o.param_groups]  # the configured rates stay
            o.load_state_dict(ckpt["optimizers"][k])
            for group, rate in zip(o.param_groups, lr):
                group["lr"] = rate
        c = ckpt["counters"]
        self.updates, self.frames, self.train_seconds = c["updates"], c["frames"], c["train_seconds"]
        self.best_score, self.done = ckpt["best_score"], ckpt["done"]
        self.last_metrics, self.best_metrics = ckpt["metrics"], ckpt["best_metrics"]
        self._resumed = ckpt
        if self.exact_resume:
            self._load_buffer(ckpt)
        log.info("stage %s: resumed at update %d", self.stage, self.updates)

    def _collector_state(self) -> dict | None:
        """TorchRL's collector state (frames, iterations) and its carrier (the envs' current
        states mid-episode), with ``train.exact_resume`` only."""
        if not self.exact_resume or self.collector is None:
            return None
        state = self.collector.state_dict()
        state.pop("policy_state_dict", None)  # the networks are saved already
        return {"state": state, "carrier": self.collector._carrier.to_dict()}

    def _buffer_dir(self) -> Path:
        return stage_checkpoint_path(self.run_dir, self.stage, "buffer").with_suffix("")

    def _save_buffer(self) -> None:
        """``buffer.dumps`` into a temporary directory, then swapped in: a crash leaves the previous
        one (its ``updates`` stamp tells which checkpoint it belongs to)."""
        final = self._buffer_dir()
        tmp, old = final.with_name(f".{final.name}.tmp"), final.with_name(f".{final.name}.old")
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        self.buffer.dumps(tmp)
        write_json(tmp / "stamp.json", {"updates": self.updates})
        if final.exists():
            final.rename(old)
        tmp.rename(final)
        shutil.rmtree(old, ignore_errors=True)

    def _load_buffer(self, ckpt: dict) -> None:
        final = self._buffer_dir()
        stamp = final / "stamp.json"
        if not stamp.is_file() or json.loads(stamp.read_text())["updates"] != self.updates:
            log.warning(
                "stage %s: no replay buffer saved with update %d; it is refilled", self.stage, self.updates
            )
            self._resumed = {**ckpt, "collector": None}
            return
        self.buffer.loads(final)

    def _apply_resumed(self) -> int:
        """Restore RNG states (after the collector's first reset) and, with an exact resume, the
        collector; returns the updates still due on the restored batch."""
        ckpt, self._resumed = self._resumed, None
        if ckpt is None:
            return 0
        torch.set_rng_state(ckpt["rng"]["torch"])
        self.env.rng.set_state(ckpt["rng"]["env"])
        if ckpt.get("collector") is None:
            return 0
        self.collector.load_state_dict(ckpt["collector"]["state"], strict=False)
        carrier = self.collector._carrier
        carrier.update(TensorDict(ckpt["collector"]["carrier"], carrier.batch_size, device=carrier.device))
        self.batch_updates = ckpt["batch_updates"]
        return int(self.cfg.collector.updates_per_batch) - self.batch_updates

    def save(self, which: str = "last") -> Path:
        path = stage_checkpoint_path(self.run_dir, self.stage, which)
        if which == "last" and self.exact_resume:
            self._save_buffer()
        save_checkpoint(path, self._payload())
        return path

    # ----------------------------------------------------------------- one update
    def _step(self, opt_names, loss: torch.Tensor) -> None:
        for k in opt_names:
            self.optimizers[k].zero_grad(set_to_none=True)
        loss.backward()
        if self.cfg.optim.max_grad_norm:
            for k in opt_names:
                params = [p for g in self.optimizers[k].param_groups for p in g["params"]]
                torch.nn.utils.clip_grad_norm_(params, self.cfg.optim.max_grad_norm, foreach=True)
        for k in opt_names:
            self.optimizers[k].step()

    def update(self) -> dict:
        batch = self.buffer.sample().to(self.device)
        loss_value, info = self._loss_value(batch)
        if not torch.isfinite(loss_value):
            raise FloatingPointError(f"stage {self.stage}: non-finite critic loss at update {self.updates}")
        self._step(("critic",), loss_value)
        out = {"loss_value": loss_value.detach(), **info}
        if self.updates % self.cfg.optim.actor_update_interval == 0:
            loss_actor = self._loss_actor(batch)
            self._step(("control", "disturbance"), loss_actor)
            out["loss_actor"] = loss_actor.detach()
        self.target_updater.step()
        self.updates += 1
        return out

    # ----------------------------------------------------------------- loop
    def evaluate(self) -> dict:
        if self.evaluator is None:
            return {}
        self.nets.eval()
        with torch.no_grad():
            metrics = self.evaluator(self.nets)
        self.nets.train()
        self.last_metrics = metrics
        self._log({f"eval/{k}": v for k, v in metrics.items()})
        if metrics.get("score", -float("inf")) > self.best_score:
            self.best_score, self.best_metrics = metrics["score"], metrics
            self.save("best")
        self._log_progress(metrics.get("score"))
        return metrics

    def rate(self) -> float:
        """Updates per second in this session (since :meth:`train` started or resumed)."""
        start, updates = self._clock
        return (self.updates - updates) / max(time.perf_counter() - start, 1e-9)

    def _log_progress(self, score) -> None:
        """One log line per evaluation: the bars are off where logs are not a terminal."""
        total, rate = int(self.stage_cfg.updates), self.rate()
        left = (total - self.updates) / rate if rate > 0 else float("nan")
        log.info(
            "stage %s: update %d/%d, %.1f upd/s, score %s (best %.4g), %s left",
            self.stage,
            self.updates,
            total,
            rate,
            "n/a" if score is None else f"{score:.4g}",
            self.best_score,
            f"{left / 60:.1f} min" if left == left else "?",
        )

    def _log(self, scalars: dict) -> None:
        if self.logger is not None:
            self.logger.log_scalars(self.stage, scalars, self.updates)

    def train(self) -> dict:
        """Run (or finish) the stage; returns the metrics of its best checkpoint."""
        total = int(self.stage_cfg.updates)
        t = self.cfg.train
        if self.updates >= total:
            log.info("stage %s already trained (%d updates)", self.stage, self.updates)
            self.done = True
            return self.best_metrics
        if self.done:  # resumed with a larger budget: train on (the best checkpoint so far stays)
            log.info("stage %s: continuing from %d to %d updates", self.stage, self.updates, total)
            self.done = False
        collector = self.collector = make_collector(
            self.env,
            self.policy,
            self.cfg.collector.frames_per_batch,
            self.cfg.collector.init_random_frames,
            self.device,
        )
        due = self._apply_resumed()
        start = time.perf_counter()
        self._clock = (start, self.updates)
        seconds_before = self.train_seconds
        pbar = progress_bar(self.progress, total=total, initial=self.updates, desc=f"stage {self.stage}")

        def run_updates(n: int) -> bool:
            """``n`` updates on the buffer (logging, evaluation, checkpoints); True when finished."""
            for _ in range(n):
                out = self.update()
                self.batch_updates += 1
                pbar.update(1)
                self.train_seconds = seconds_before + time.perf_counter() - start
                if self.updates % t.log_interval == 0:
                    scalars = {k: v.item() for k, v in out.items()}
                    pbar.set_postfix({k: f"{v:.3g}" for k, v in scalars.items() if k.startswith("loss")})
                    self._log({**scalars, "frames": self.frames, "updates_per_second": self.rate()})
                if self.updates % t.eval_interval == 0 or self.updates >= total:
                    self.evaluate()
                if self.updates >= total:
                    return True
                if self.updates % t.checkpoint_interval == 0:
                    self.save("last")
            return False

        try:
            if not run_updates(due):  # an exact resume first finishes the restored batch
                for data in collector:
                    self.buffer.extend(transitions(data, self.loss.rule.h_value))
                    self.frames += data.numel()
                    self.batch_updates = 0
                    if len(self.buffer) < self.cfg.collector.init_random_frames:
                        continue
                    if run_updates(int(self.cfg.collector.updates_per_batch)):
                        break
        finally:
            collector.shutdown()
            self.collector = None
            pbar.close()
        self.done = True
        self.save("last")
        if not stage_checkpoint_path(self.run_dir, self.stage, "best").is_file():
            self.best_metrics = self.last_metrics
            self.save("best")
        return self.best_metrics
