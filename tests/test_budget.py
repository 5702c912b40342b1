"""``budget.minutes``: a plan within a wall-clock budget (ras_torchrl/budget.py)."""

import json
import logging
import time

import pytest
from cli import TINY_NETS
from cli import run_cli as run
from test_convergence import DI, algo, scripted

from ras_torchrl.budget import TimeBudget
from ras_torchrl.trainer import StageTrainer


class Clock:
    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


def test_each_step_gets_its_share_of_the_time_left():
    clock = Clock()
    budget = TimeBudget(10, {"H": 1, "V": 2, "RA": 1, "eval": 1}, ["H", "V", "RA", "eval", "export"], clock)
    assert budget.allot("H") == pytest.approx(600 * 1 / 5)
    clock.now = 60.0  # H used half of its 120 s: the rest goes to the steps after it
    assert budget.allot("V") == pytest.approx(540 * 2 / 4)
    clock.now = 400.0  # V overran its 270 s: the later steps get less
    assert budget.allot("RA") == pytest.approx(200 * 1 / 2)
    assert budget.allot("export") is None  # no share: it takes what it takes
    clock.now = 700.0
    assert budget.allot("eval") == 0.0  # nothing left
    assert budget.metrics()["budget_seconds_V"] == pytest.approx(270) and budget.used() == 700
    assert TimeBudget(None, {"H": 1}, ["H"]).allot("H") is None
    with pytest.raises(ValueError, match="budget.minutes"):
        TimeBudget(0, {"H": 1}, ["H"])
    with pytest.raises(ValueError, match="budget.shares"):
        TimeBudget(1, {"H": 0}, ["H"])


def test_a_stage_stops_at_its_time_limit_evaluated_and_stays_done(tmp_path, caplog):
    evaluator, calls = scripted([0.1 * k for k in range(1, 10_000)])  # always improving
    trainer = StageTrainer(DI, "H", algo(10**6, patience=None), tmp_path, evaluator=evaluator, time_limit=1.0)
    start = time.perf_counter()
    with caplog.at_level(logging.WARNING):
        trainer.train()
    assert time.perf_counter() - start < 30
    assert trainer.stop_reason == "time" and trainer.converged is False and trainer.updates < 10**6
    assert "budget.minutes" in caplog.text
    assert trainer.best_score == pytest.approx(0.1 * len(calls))  # the update it stopped at was evaluated
    again = StageTrainer(DI, "H", algo(10**6, patience=None), tmp_path, evaluator=evaluator, resume=True)
    again.train()
    assert again.updates == trainer.updates  # a stage that ended at its share stays done


def test_stage_all_within_its_budget(tmp_path):
    """``stage=all`` with a budget far below its updates: every stage stops at its share, the
    evaluation skips what it has no time for, and the whole run but the export (which has no
    share) stays near the budget."""
    minutes = 0.4
    run(
        [
            "stage=all",
            "env=double_integrator",
            "experiment=quick",
            *TINY_NETS,
            "algo.stages.H.updates=1000000",
            "algo.stages.V.updates=1000000",
            "algo.stages.RA.updates=1000000",
            f"budget.minutes={minutes}",
            "eval.gradient.iterations=100000",
            "eval.gradient.patience=100000",
            "export.formats=[onnx]",
            f"hydra.run.dir={tmp_path}",
        ]
    )
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["budget_minutes"] == minutes
    for stage in ("H", "V", "RA"):
        assert m[f"stop_{stage}"] == "time" and m[f"updates_{stage}"] < 1_000_000
        assert m[f"train_seconds_{stage}"] <= m[f"budget_seconds_{stage}"] + 15
    # the export has no share and takes what it takes (23 s under load); the grid reference, solved
    # before any allotment, and the steps with a share keep to the budget, but for one update's
    # evaluation and one falsifier step
    assert m["budget_seconds_used"] - m["budget_spent_export"] < minutes * 60 + 30
    assert "ras_success_rate" in m  # the learned adversary always runs
    report = (tmp_path / "report.md").read_text()
    assert "budget.minutes" in report
    assert f"V {m['budget_spent_V']:.0f} s of {m['budget_seconds_V']:.0f}" in report  # what each stage took
    # a later run with a budget of its own in the same directory: the earlier run's figures go
    run(["stage=export", "env=double_integrator", "experiment=quick", *TINY_NETS, "budget.minutes=5",
         "export.formats=[onnx]", f"hydra.run.dir={tmp_path}"])  # fmt: skip
    later = json.loads((tmp_path / "metrics.json").read_text())
    assert later["budget_minutes"] == 5 and "budget_spent_export" in later
    assert not any(k.startswith(("budget_seconds_H", "budget_spent_H", "budget_spent_eval")) for k in later)
