"""The two-stage pipeline composed by Hydra: ``stage=H|V|RA|all|eval`` in one run directory.

``all`` runs H, then V (whose target is ``H_g`` of the best stage-H checkpoint), then the RA
baseline, then the evaluation of Claims 2 and 3, then the export of ``pi_RAS`` (``export/``).
"""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from envs import Problem

from .budget import TimeBudget
from .checkpoint import (
    CheckpointError,
    atomic_write,
    load_checkpoint,
    load_stage,
    resolve_stage_checkpoint,
    stage_checkpoint_path,
    write_json,
)
from .config import certify_method, plan, validate_eval
from .export import export_policy
from .figures import learned_sets_figure, tubes_figure
from .logger import make_logger
from .policy import SwitchingPolicy
from .report import precision_warning, write_report
from .stages import STAGES
from .trainer import StageTrainer, check_resumable, fresh_states
from .verification.best_response import BestResponseSettings
from .verification.certify import certify, summarize
from .verification.claims import evaluate_claims
from .verification.falsifier import GradientSettings
from .verification.grid_reference import grid_sets, learned_values_on_grid
from .verification.policy_gap import CORNERS_OVERRIDES, actor_limits_the_set, lookahead_networks, policy_gap
from .verification.set_quality import MAX_FAILURES, SetEvaluator
from .verification.tubes import certify_tubes, summarize_tubes

log = logging.getLogger(__name__)
#: the figures of ``certificate.json`` that ``metrics.json`` holds too (as ``certificate_<name>``)
#: (both methods, then the grid's, then the tubes')
CERTIFICATE_METRICS = ("method", "certified_fraction", "seconds",
                       "certified_volume", "undecided_volume", "falsified_volume", "learned_volume",
                       "step_bound", "cells", "horizon_fraction", "entry_fraction", "entry_steps_median",
                       "starts", "steps")  # fmt: skip

#: the steps of a plan that train (and checkpoint) a stage
TRAINED = tuple(STAGES)
#: the finished stages a step of a plan needs (from this run, an earlier step, or *_checkpoint=)
NEEDS = {
    **{s.name: s.needs for s in STAGES.values()},
    **dict.fromkeys(("eval", "export", "certify"), ("H", "V")),
}
#: the metric a run returns to Hydra per stage, the objective of sweepers (hydra/sweeper=ras_optuna)
OBJECTIVES = {**{s: f"score_{s}" for s in STAGES}, "all": "score_V", "eval": "ras_accuracy"}


def objective(stage: str, metrics: dict) -> float | None:
    """What a run returns: the best set-quality score of the stage it trains (``all``: stage V's,
    the RAS set), the Claim 2 accuracy for ``eval``, ``None`` for ``export``; higher is better."""
    value = metrics.get(OBJECTIVES.get(stage, ""))
    return None if value is None else float(value)


class Pipeline:
    """Runs the configured stages of one run directory; see ``conf/config.yaml``."""

    def __init__(self, cfg: DictConfig, problem: Problem, run_dir: Path):
        """``cfg``: a config that passed :func:`ras_torchrl.config.validate`."""
        self.cfg, self.problem, self.run_dir = cfg, problem, Path(run_dir)
        self.device = torch.device(cfg.device)
        self.metrics_path = self.run_dir / "metrics.json"
        self.metrics = json.loads(self.metrics_path.read_text()) if self.metrics_path.is_file() else {}
        self._reference = None
        self.preflight()

    def preflight(self) -> None:
        """Before any work: every finished stage the plan needs is there and fits the problem, and
        nothing is lost (a stage whose checkpoints the run directory holds is continued with
        ``resume=true``, never retrained over, and only for the problem it was trained on)."""
        steps = plan(self.cfg)
        p, most = self.problem, self.cfg.certify.max_dim
        method = certify_method(self.cfg, p.state_dim) if "certify" in steps else None
        if method == "tubes" and self.cfg.certify.tubes.max_generators <= p.state_dim:
            raise ValueError(
                f"certify.tubes.max_generators ({self.cfg.certify.tubes.max_generators}) must exceed "
                f"{p.name}'s {p.state_dim} state dimensions"
            )
        if method == "grid" and p.state_dim > most:
            raise ValueError(
                f"stage certify: {p.name} has {p.state_dim} state dimensions, more than certify.max_dim="
                f"{most}: a grid of cells cannot cover it (docs/certification.md, 'Scale'); "
                "certify.method=tubes certifies trajectories from start boxes instead"
            )
        for i, step in enumerate(steps):  # what no earlier step of the plan trains must exist now
            for need in NEEDS.get(step, ()):
                if need not in steps[:i]:
                    self._load(need, f"stage {step}", only_check=True)
        if "eval" in steps and self.cfg.get("ra_checkpoint"):  # asked for by name: it must be there
            self._load("RA", "stage eval (ra_checkpoint=)", only_check=True)
        trained = [s for s in steps if s in TRAINED]
        held = [
            s
            for s in trained
            if any(stage_checkpoint_path(self.run_dir, s, w).is_file() for w in ("last", "best"))
        ]
        if held and not self.cfg.resume:
            raise CheckpointError(
                f"{self.run_dir} already holds stage {', '.join(held)} checkpoints: resume=true continues "
                "them, another hydra.run.dir starts a new run (nothing was overwritten)"
            )
        for stage in held:  # resume=true: the stage goes on for the problem it was trained on
            last, best = (stage_checkpoint_path(self.run_dir, stage, w) for w in ("last", "best"))
            if not last.is_file():  # only the best: nothing to continue, and a new stage would replace it
                raise CheckpointError(
                    f"{self.run_dir} holds {best.name} but no {last.name}: stage {stage} has nothing to "
                    f"continue, and training it again would replace {best.name}. Move checkpoints/"
                    f"{best.name} away to train stage {stage} from its first update, or use another "
                    "hydra.run.dir (nothing was overwritten)"
                )
            check_resumable(load_checkpoint(last, self.problem, stage), self.cfg.algo, stage)
        if self.cfg.resume and trained and not any((self.run_dir / "checkpoints").glob("*.pt")):
            # a mistyped directory, or a run (or a sweep's job) stopped before its first checkpoint
            log.warning("resume=true, but %s holds no checkpoints: this is a new run", self.run_dir)

    # ----------------------------------------------------------------- helpers
    def reference(self):
        """The tabular solution of a 2-D or 3-D problem (ground truth for IoU), else ``None``."""
        if self.problem.state_dim not in (2, 3) or not self.cfg.eval.grid_reference:
            return None
        if self._reference is None:
            from .tabular.solver import solve_from_config

            grid = self.cfg.eval.grid
            log.info("tabular reference on a %d-point grid", grid.resolution)
            start = time.perf_counter()
            self._reference = solve_from_config(
                self.problem,
                grid,
                cache=self.run_dir / "grid_reference.pt",  # every stage of the run solves it once
                gamma=self.cfg.algo.gamma,
                device=self.device,
                progress=self.cfg.progress_bar,
            )
            log.info("tabular reference ready in %.1f s", time.perf_counter() - start)
        return self._reference

    def source(self, stage: str):
        """Where a stage's checkpoint comes from: ``<stage>_checkpoint=...`` or this run directory."""
        return self.cfg.get(f"{stage.lower()}_checkpoint") or self.run_dir

    def _load(self, stage: str, needed_by: str, only_check: bool = False):
        """``load_stage`` of ``stage`` from :meth:`source` (or, ``only_check``, find its file and check
        its problem, constants and stage, without building networks), with an error that says who
        needs it and how to provide it."""
        try:
            if only_check:
                path = resolve_stage_checkpoint(self.source(stage), stage)
                load_checkpoint(path, self.problem, stage)
                return path
            return load_stage(self.problem, self.source(stage), stage, self.device)
        except CheckpointError as exc:
            raise CheckpointError(
                f"{needed_by} needs a trained stage {stage}: {exc}. Pass {stage.lower()}_checkpoint="
                f"<checkpoint file or run dir>, or train stage {stage} for this problem first."
            ) from exc

    def save_metrics(self, new: dict) -> None:
        self.metrics.update(new)
        write_json(self.metrics_path, self.metrics)

    # ----------------------------------------------------------------- stages
    def set_evaluator(self, stage: str, h_nets=None) -> SetEvaluator:
        """The training score of ``stage`` (its best checkpoint and stop rule): rollouts of
        ``eval.train_steps`` steps, or of the evaluation's own horizon ``eval.steps`` where that is
        null, so that a reach the evaluation counts is not a failure while training. It keeps the
        states of its failed claims only for a stage whose batches draw on them (``failure_share``)."""
        ev = self.cfg.eval
        steps = ev.steps if ev.train_steps is None else ev.train_steps
        return SetEvaluator(
            self.problem,
            stage,
            self.cfg.algo.hg_threshold,
            self.reference(),
            h_nets,
            n_states=ev.train_states,
            steps=steps,
            seed=self.cfg.seed,
            max_failures=MAX_FAILURES if fresh_states(self.cfg.algo, stage)[1] else 0,
        )

    def train_stage(self, stage: str, logger, time_limit: float | None = None) -> None:
        """Train ``stage`` (for at most ``time_limit`` seconds, :mod:`ras_torchrl.budget`)."""
        h_nets = h_value = None
        provenance = {}
        if STAGES[stage].needs:  # stage V: H_g from the frozen stage H
            (need,) = STAGES[stage].needs
            h_nets, h_ckpt = self._load(need, f"stage {stage}")
            h_value = h_nets.value()
            provenance = {"h_checkpoint": h_ckpt["path"]}
        algo = self.cfg.algo
        evaluator = self.set_evaluator(stage, h_nets)
        trainer = StageTrainer(
            self.problem,
            stage,
            algo,
            self.run_dir,
            device=self.device,
            seed=self.cfg.seed + STAGES[stage].seed_offset,
            h_value=h_value,
            evaluator=evaluator,
            logger=logger,
            resume=self.cfg.resume,
            provenance=provenance,
            progress=self.cfg.progress_bar,
            time_limit=time_limit,
        )
        best = trainer.train()
        self.save_metrics(
            {
                **{k: v for k, v in best.items() if k not in ("score", "gamma")},
                f"score_{stage}": best.get("score"),
                f"gamma_{stage}": best.get("gamma"),  # the discount its best checkpoint was trained at
                f"discounts_{stage}": trainer.discounts[: trainer.retries + 1],  # the ones it ran at, in turn
                f"train_seconds_{stage}": trainer.train_seconds,
                f"updates_{stage}": trainer.updates,
                f"best_at_{stage}": trainer.best_at,  # the update its best checkpoint is from
                f"stop_{stage}": trainer.stop_reason,
                f"converged_{stage}": trainer.converged,
                f"frames_{stage}": trainer.frames,
            }
        )

    def evaluate(self, time_limit: float | None = None) -> None:
        """Claims 2 and 3 under every adversary (``eval.*``), then ``metrics.json``,
        ``counterexamples.pt``, ``values.npz`` (2-D), ``sets.png`` and ``report.md``; with a
        ``time_limit`` (seconds), no adversary starts after it and the falsifier stops there."""
        validate_eval(self.cfg.eval)
        pi_ras, sources = self.switching_policy("eval")
        h_nets, v_nets, hg_threshold = pi_ras.h_nets, pi_ras.v_nets, pi_ras.hg_threshold
        try:
            ra_nets, ra_ckpt = self._load("RA", "stage eval")
            sources["RA"] = ra_ckpt["path"]
        except CheckpointError as exc:
            if self.cfg.get("ra_checkpoint"):  # asked for by name: an error, not a skipped baseline
                raise
            log.warning("no RA baseline, Claim 3 figures skipped: %s", exc)
            ra_nets = None
        e = self.cfg.eval
        deadline = None if time_limit is None else time.monotonic() + time_limit
        with torch.no_grad():
            start = time.perf_counter()
            log.info(
                "eval: claims 2 and 3, %d starts inside and %d outside, %d steps, adversaries %s",
                e.n_inside,
                e.n_outside,
                e.steps,
                list(e.adversaries),
            )
            claims, counterexamples = evaluate_claims(
                self.problem,
                h_nets,
                v_nets,
                ra_nets,
                hg_threshold,
                e.n_inside,
                e.n_outside,
                e.steps,
                self.cfg.seed,
                tuple(e.adversaries),
                e.worst_case_samples,
                gradient=GradientSettings(**e.gradient),
                best_response=BestResponseSettings(
                    self.cfg.algo, hg_threshold=hg_threshold, seed=self.cfg.seed, **e.best_response
                ),
                truth=self.grid_ras_set(),
                plotted=e.plot_counterexamples,
                progress=self.cfg.progress_bar,
                deadline=deadline,
            )
            log.info("eval: claims done in %.1f s", time.perf_counter() - start)
            torch.save(counterexamples, self.run_dir / "counterexamples.pt")
            # the claims first: a failure in the figures below loses none of the evaluation
            self.save_metrics({**claims, "eval_sources": sources})  # the checkpoints evaluated
            log.info("claims: %s", claims)
            if warning := precision_warning(claims):
                log.warning('eval: %s (report.md, "Where it fails")', warning)
            self.policy_or_value(pi_ras, deadline)
            if self.reference() is not None:
                start = time.perf_counter()
                self.write_grid_values(h_nets, v_nets, ra_nets, hg_threshold)
                log.info("eval: values.npz written in %.1f s", time.perf_counter() - start)
            start = time.perf_counter()
            self.write_figure(h_nets, v_nets, ra_nets, hg_threshold)
            log.info("eval: sets.png written in %.1f s", time.perf_counter() - start)
        write_report(self.run_dir, self.problem, self.cfg, self.metrics, counterexamples)
        log.info("eval: report written to %s", self.run_dir / "report.md")

    def policy_or_value(self, pi_ras: SwitchingPolicy, deadline: float | None) -> None:
        """``policy_gap_*`` (``eval.policy_gap``, 2-D and 3-D problems with the grid reference):
        whether the starts the learned set misses are the actor's or the value's, with a warning
        when the actor limits the set."""
        e = self.cfg.eval
        stale = [k for k in self.metrics if k.startswith("policy_gap_")]
        if stale:  # an earlier evaluation's figures are not this one's
            self.metrics = {k: v for k, v in self.metrics.items() if k not in stale}
            self.save_metrics({})
        truth = self.grid_ras_set()
        if truth is None or not e.policy_gap or pi_ras.v_nets.lookahead:
            return
        if lookahead_networks(pi_ras.v_nets) is None:
            log.info("eval: policy or value skipped: a Q critic, or a control box of more than 4 corners")
            return
        if deadline is not None and time.monotonic() >= deadline:
            log.info("eval: policy or value skipped, the time budget is spent")
            return
        start = time.perf_counter()
        gap = policy_gap(self.problem, pi_ras, truth, e.policy_gap, e.steps, self.cfg.seed)
        self.save_metrics(gap)
        log.info("eval: policy or value %s in %.1f s", gap, time.perf_counter() - start)
        if actor_limits_the_set(gap):
            log.warning(
                "from %d starts of the grid's RAS set that {V > 0} misses, pi_RAS succeeds from %.2f and "
                "the same pi_RAS looking one step ahead over the box corners from %.2f: the actor limits the "
                "set; training stages V and RA with %s may lift it (docs/ablations.md)",
                gap["policy_gap_starts"],
                gap["policy_gap_pi_ras"],
                gap["policy_gap_lookahead"],
                CORNERS_OVERRIDES,
            )

    def switching_policy(self, step: str) -> tuple[SwitchingPolicy, dict]:
        """``pi_RAS`` of the stage-H and stage-V checkpoints (both checked before either is built)
        for ``step``, and their paths."""
        for stage in NEEDS[step]:
            self._load(stage, f"stage {step}", only_check=True)
        h_nets, h_ckpt = self._load("H", f"stage {step}")
        v_nets, v_ckpt = self._load("V", f"stage {step}")
        policy = SwitchingPolicy(self.problem, h_nets, v_nets, v_ckpt["hg_threshold"])
        return policy, {"H": h_ckpt["path"], "V": v_ckpt["path"]}

    def export(self) -> None:
        """``export/``: ``pi_RAS`` and the H / V values as ONNX and ``torch.export`` files, each checked
        against the Python policy (:func:`ras_torchrl.export.export_policy`)."""
        policy, sources = self.switching_policy("export")
        e = self.cfg.export
        start = time.perf_counter()
        export_policy(
            policy,
            self.run_dir / "export",
            tuple(e.formats),
            e.check_states,
            e.tolerance,
            self.cfg.seed,
            sources=sources,
        )
        log.info("export: written in %.1f s", time.perf_counter() - start)

    def certify(self) -> None:
        """``certificate/``: what of the learned RAS set ``pi_RAS`` provably does the RAS task for
        (:mod:`ras_torchrl.verification.certify` on a grid of cells, or
        :mod:`ras_torchrl.verification.tubes` from start boxes; ``certify.method``),
        ``certificate.json``, ``boxes.npz``, their figure, and the ``certificate_*`` figures of
        ``metrics.json`` (and ``report.md``)."""
        c, p = self.cfg.certify, self.problem
        policy, sources = self.switching_policy("certify")
        policy = policy.to("cpu").double()
        stored = self.run_dir / "counterexamples.pt"
        counterexamples = torch.load(stored, weights_only=True) if stored.is_file() else None
        found = [] if counterexamples is None else list(counterexamples["ras"].values())  # per adversary
        failures = torch.cat([f["x0"] for f in found]) if found else None
        sequences = torch.cat([f["disturbances"] for f in found]) if found else torch.zeros(0)
        samples = p.sample(c.samples, generator=torch.Generator().manual_seed(self.cfg.seed)).double()
        out = self.run_dir / "certificate"
        out.mkdir(exist_ok=True)
        if certify_method(self.cfg, p.state_dim) == "grid":
            summary, arrays = self._certify_grid(policy, samples, failures, out / "certificate.png")
        else:
            steps = None if counterexamples is None else counterexamples["steps"]
            summary, arrays = self._certify_tubes(policy, samples, failures, steps, out / "certificate.png")
        write_json(
            out / "certificate.json",
            {"problem": p.name, **summary, "action_margin": c.action_margin, "sources": sources},
        )
        atomic_write(
            out / "boxes.npz",
            lambda f: np.savez(
                f,
                **{k: a.numpy() for k, a in arrays.items()},
                # the falsified boxes' counterexamples: starts and disturbance sequences (OpenLoop)
                counterexample_x0=np.zeros((0, p.state_dim)) if failures is None else failures.numpy(),
                counterexample_disturbances=sequences.numpy(),
            ),
        )
        # an earlier certificate's figures (of the other method, say) are not this one's
        self.metrics = {k: v for k, v in self.metrics.items() if not k.startswith("certificate_")}
        self.save_metrics({f"certificate_{k}": summary[k] for k in CERTIFICATE_METRICS if k in summary})
        log.info(
            "certify (%s): %.3f of the learned RAS set certified in %.1f s",
            summary["method"],
            summary["certified_fraction"],
            summary["seconds"],
        )
        if (self.run_dir / "report.md").is_file():
            write_report(self.run_dir, p, self.cfg, self.metrics, counterexamples)

    def _certify_grid(self, policy: SwitchingPolicy, samples, failures, figure: Path) -> tuple[dict, dict]:
        """The grid certificate: its summary, the cells' arrays of ``boxes.npz``, its figure."""
        c, p = self.cfg.certify, self.problem
        log.info("certify: about %d cells over the sampling box of %s", c.cells, p.name)
        cert = certify(
            p,
            policy,
            c.cells,
            c.max_rounds,
            self.cfg.progress_bar,
            c.minutes,
            c.splits,
            action_margin=c.action_margin,
        )
        v = policy.v_nets.value()
        summary, lower, upper, status = summarize(cert, lambda x: v(x).squeeze(-1) > 0, samples, failures)
        point, dims = list(self.cfg.env.slice.point), tuple(self.cfg.env.slice.dims)
        learned_sets_figure(
            p,
            {"AS": lambda x: policy.hg(x.double()) > 0, "RAS": lambda x: v(x.double()).squeeze(-1) > 0},
            figure,
            point,
            dims,
            title=f"{p.name}: certified cells ({summary['certified_fraction']:.3f} of the learned RAS set)",
            filled={"certified": (cert.contains, "tab:blue")},
        )
        return {"method": "grid", **summary}, {"lower": lower, "upper": upper, "status": status}

    def _certify_tubes(
        self, policy: SwitchingPolicy, samples, failures, failure_steps: int | None, figure: Path
    ) -> tuple[dict, dict]:
        """The tubes' certificate from ``certify.tubes.starts`` boxes centred on ``samples`` of the
        learned RAS set: its summary, the start boxes' arrays of ``boxes.npz``, its figure.
        ``failures``: the counterexample starts, failed within ``failure_steps`` steps."""
        c, p = self.cfg.certify, self.problem
        t = c.tubes
        with torch.no_grad():
            centres = samples[policy.v_nets.value()(samples).squeeze(-1) > 0][: t.starts]
        if not len(centres):
            log.warning("certify: the learned RAS set holds none of certify.samples: no start box to certify")
        half = t.width * (p.sample_high - p.sample_low).double() / 2
        steps = t.steps or self.cfg.eval.steps
        log.info("certify: tubes of %d steps from %d start boxes of %s", steps, len(centres), p.name)
        cert = certify_tubes(
            p,
            policy,
            centres - half,
            centres + half,
            steps,
            t.max_generators,
            c.action_margin,
            progress=self.cfg.progress_bar,
            minutes=c.minutes,
        )
        summary, status = summarize_tubes(cert, failures, failure_steps)
        point, dims = list(self.cfg.env.slice.point), tuple(self.cfg.env.slice.dims)
        tubes_figure(p, cert, figure, point, dims)
        arrays = {"lower": cert.lower, "upper": cert.upper, "status": status, "horizon": cert.horizon,
                  "entry_step": cert.entry, "median_width": cert.width}  # fmt: skip
        return summary, arrays

    def grid_ras_set(self):
        """Membership of the grid's RAS set (``V > 0``) at any state on 2-D problems, else ``None``."""
        ref = self.reference()
        return None if ref is None else grid_sets(ref)["RAS"]

    def write_grid_values(self, h_nets, v_nets, ra_nets, hg_threshold: float) -> None:
        """``values.npz``: learned H_margin, H, H_g, V (and V_RA) on the tabular solver's grid."""
        values = learned_values_on_grid(self.reference(), h_nets, v_nets, ra_nets, hg_threshold)
        np.savez(self.run_dir / "values.npz", **values)

    def write_figure(self, h_nets, v_nets, ra_nets, hg_threshold: float) -> None:
        """``sets.png``: the learned sets on the slice ``env.slice`` (with the grid sets in 2-D)."""
        p = self.problem
        pi_ras = SwitchingPolicy(p, h_nets, v_nets, hg_threshold)  # its H_g is the one the switch uses
        sets = {"AS": lambda x: pi_ras.hg(x) > 0, "RAS": lambda x: v_nets.value()(x).squeeze(-1) > 0}
        if ra_nets is not None:
            sets["RA"] = lambda x: ra_nets.value()(x).squeeze(-1) > 0
        reference = None if self.reference() is None else grid_sets(self.reference())
        point, dims = list(self.cfg.env.slice.point), tuple(self.cfg.env.slice.dims)
        learned_sets_figure(
            p,
            sets,
            self.run_dir / "sets.png",
            point,
            dims,
            reference,
            title=f"{p.name}: learned sets, slice through {point}",
            device=self.device,
        )

    def run(self, identity: dict | None = None) -> dict:
        """Run the plan of ``stage=``, logged as one run (``identity``: its name, group, job type
        and tags, :func:`ras_torchrl.sweep.job_identity`), finished when the plan ends or fails."""
        hparams = OmegaConf.to_container(self.cfg, resolve=True)  # the run's config, as hyperparameters
        exp_name = f"{self.problem.name}_{self.cfg.stage}"
        with make_logger(
            self.cfg.logger, self.run_dir, exp_name, hparams, resume=self.cfg.resume, **(identity or {})
        ) as logger:
            budget = TimeBudget(self.cfg.budget.minutes, self.cfg.budget.shares, plan(self.cfg))
            if budget.minutes is not None:
                # a new budget: an earlier run's allotments and seconds in this directory are not its own
                self.metrics = {k: v for k, v in self.metrics.items() if not k.startswith("budget_")}
                self.reference()  # the grid reference counts against the budget, before any allotment
            for stage in plan(self.cfg):
                with budget.step(stage) as seconds:
                    if seconds is not None:
                        self.save_metrics(budget.metrics())
                    if stage == "eval":
                        self.evaluate(seconds)
                    elif stage == "export":
                        self.export()
                    elif stage == "certify":
                        self.certify()
                    else:
                        self.train_stage(stage, logger, seconds)
            if budget.minutes is not None:
                self.save_metrics({**budget.metrics(), "budget_seconds_used": budget.used()})
            logger.log_results(self.run_dir, self.problem, self.metrics)
        return self.metrics
