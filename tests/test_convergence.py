"""Stages that stop when they are done (``algo.train.stop``), and say whether they had converged."""

import logging
from pathlib import Path

import pytest
import torch

from envs import get_problem
from ras_torchrl.checkpoint import load_checkpoint
from ras_torchrl.config import load_group
from ras_torchrl.report import stage_stop_lines
from ras_torchrl.trainer import StageTrainer

CONF = Path(__file__).resolve().parents[1] / "conf"
DI = get_problem("double_integrator")


def algo(updates: int, patience, min_updates: int = 0, retry_gammas=()):
    cfg = load_group(CONF / "algo" / "ddpg.yaml")
    cfg.network.actor_hidden, cfg.network.critic_hidden = [16], [32]
    cfg.collector.update(num_envs=8, frames_per_batch=64, updates_per_batch=4, init_random_frames=128)
    cfg.stages.H.update(updates=updates, batch_size=32, episode_steps=6, retry_gammas=list(retry_gammas))
    cfg.train.update(eval_interval=4, checkpoint_interval=8)
    cfg.train.stop.update(patience=patience, tolerance=0.01, min_updates=min_updates)
    return cfg


def scripted(scores):
    """An evaluator that returns the next score of ``scores`` (then the last one again)."""
    calls = []

    def evaluator(nets):
        calls.append(len(calls))
        return {"score": scores[min(len(calls) - 1, len(scores) - 1)]}

    return evaluator, calls


def test_a_stage_stops_once_its_score_stops_improving_and_stays_stopped(tmp_path):
    # improves at the 1st, 2nd and 3rd evaluations, then within the tolerance only
    evaluator, calls = scripted([0.1, 0.2, 0.3, 0.305, 0.309, 0.301, 0.3])
    trainer = StageTrainer(DI, "H", algo(400, patience=3), tmp_path, evaluator=evaluator)
    best = trainer.train()
    assert trainer.stop_reason == "patience" and trainer.converged
    assert trainer.updates == 24 and len(calls) == 6  # 3 evaluations after the last improvement (12)
    assert best["score"] == 0.309  # the best checkpoint is still the best score's
    # resumed with the same rule, it is already trained; with a larger patience it goes on
    again = StageTrainer(DI, "H", algo(400, patience=3), tmp_path, evaluator=evaluator, resume=True)
    again.train()
    assert again.updates == 24
    more = StageTrainer(DI, "H", algo(40, patience=None), tmp_path, evaluator=evaluator, resume=True)
    more.train()
    assert more.updates == 40 and more.stop_reason == "budget"


def test_a_stage_at_its_budget_still_improving_is_flagged(tmp_path, caplog):
    evaluator, _ = scripted([0.1 * k for k in range(1, 20)])  # improves at every evaluation
    trainer = StageTrainer(DI, "H", algo(24, patience=None), tmp_path / "a", evaluator=evaluator)
    with caplog.at_level(logging.WARNING):
        trainer.train()
    assert trainer.stop_reason == "budget" and trainer.converged is False
    assert "has not converged" in caplog.text
    flat, _ = scripted([0.5])  # no improvement after the first evaluation
    plateau = StageTrainer(DI, "H", algo(24, patience=None), tmp_path / "b", evaluator=flat)
    plateau.train()
    assert plateau.stop_reason == "budget" and plateau.converged is True


def test_no_stop_before_min_updates(tmp_path):
    """Early scores swing while the policies settle: the rule does not end a stage before
    ``min_updates``, however long it has not improved."""
    evaluator, _ = scripted([0.5, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.6, 0.6])
    trainer = StageTrainer(DI, "H", algo(400, patience=2, min_updates=40), tmp_path, evaluator=evaluator)
    trainer.train()
    assert trainer.stop_reason == "patience" and trainer.updates == 48  # improved at 40, then 2 evaluations


def test_the_warm_ups_scores_are_no_bound_to_beat(tmp_path):
    """A control policy can score high against an early, weak learned disturbance: the first
    evaluation at or after ``min_updates`` replaces the warm-up's best checkpoint and the score the
    stop rule compares against, whatever its score. Later evaluations compete with it as usual."""
    # a peak at 4 (0.9), lower after the warm-up (0.3 at 16), improving to 0.6 at 24, then flat
    scores = [0.9, 0.1, 0.2, 0.3, 0.4, 0.6, 0.6, 0.6, 0.6, 0.6]
    evaluator, calls = scripted(scores)
    trainer = StageTrainer(DI, "H", algo(400, patience=2, min_updates=16), tmp_path, evaluator=evaluator)
    best = trainer.train()
    assert best["score"] == 0.6 and trainer.best_at == 24
    assert trainer.stop_reason == "patience" and trainer.updates == 32  # 2 evaluations after 24
    saved = load_checkpoint(tmp_path / "checkpoints" / "H_best.pt", DI, "H")
    assert saved["counters"]["updates"] == 24 and saved["best_at"] == 24
    # without the warm-up, the 0.9 at the 1st evaluation stays the best and stops the stage at 12
    evaluator, _ = scripted(scores)
    early = StageTrainer(DI, "H", algo(400, patience=2), tmp_path / "b", evaluator=evaluator)
    assert early.train()["score"] == 0.9 and early.best_at == 4 and early.updates == 12


def test_a_set_that_still_grows_is_not_stopped_while_its_policy_settles(tmp_path):
    """With a grid, the score is the IoU times the precision of the claims. While the precision
    falls behind a set that still grows, the IoU's progress keeps the stage going; once neither
    improves, it stops."""
    iou = [0.5, 0.6, 0.7, 0.8, 0.9, 0.9, 0.9, 0.9, 0.9]
    precision = [0.9, 0.6, 0.6, 0.6, 0.6, 0.95, 0.95, 0.95, 0.95]
    calls = []

    def evaluator(nets):
        k = min(len(calls), len(iou) - 1)
        calls.append(k)
        return {"score": iou[k] * precision[k], "ras_iou_vs_grid": iou[k], "ras_precision": precision[k]}

    trainer = StageTrainer(DI, "H", algo(400, patience=3), tmp_path, evaluator=evaluator)
    best = trainer.train()
    # the score's best (0.45 at the 1st evaluation) is not beaten until the 6th (0.855); the IoU
    # improves at the 2nd to 5th. Stopped 3 evaluations after the 6th
    assert trainer.stop_reason == "patience" and trainer.updates == 36 and len(calls) == 9
    assert best["score"] == 0.9 * 0.95
    iou_only = [dict(score=0.5, ras_iou_vs_grid=0.5)] + [dict(score=0.4, ras_iou_vs_grid=0.5)] * 9
    trainer = StageTrainer(
        DI, "H", algo(400, patience=3), tmp_path / "b", evaluator=lambda n: iou_only.pop(0)
    )
    trainer.train()
    assert trainer.updates == 16  # no progress on either after the 1st: 3 evaluations later


def test_a_stopped_stage_goes_on_at_its_retry_discounts_while_they_improve(tmp_path, monkeypatch):
    """``retry_gammas``: once the rule stops the stage, it goes on at the next discount from its best
    checkpoint, with its full patience; a discount that does not improve it ends the stage."""
    # gamma 0.95: improves to the 3rd evaluation (12), stops at 24. 0.8: improves at 28, stops at
    # 40. 0.7: no improvement, stops at 52; 0.6 is never run
    scores = [0.1, 0.2, 0.3, 0.3, 0.3, 0.3, 0.35, 0.35, 0.35, 0.35, 0.3, 0.3, 0.3, 0.9]
    evaluator, calls = scripted(scores)
    best_path = tmp_path / "checkpoints" / "H_best.pt"
    restored = []
    original = StageTrainer._retry

    def spy(trainer):
        best = load_checkpoint(best_path)["loss"] if best_path.is_file() else None
        moved = original(trainer)
        if moved:
            now = trainer.loss.state_dict()
            restored.append(all(torch.equal(now[k], v) for k, v in best.items()))
        return moved

    monkeypatch.setattr(StageTrainer, "_retry", spy)
    cfg = algo(400, patience=3, retry_gammas=[0.8, 0.7, 0.6])
    trainer = StageTrainer(DI, "H", cfg, tmp_path, evaluator=evaluator)
    best = trainer.train()
    assert trainer.updates == 52 and len(calls) == 13 and trainer.stop_reason == "patience"
    assert trainer.retries == 2 and trainer.gamma == 0.7 and float(trainer.loss.gamma) == pytest.approx(0.7)
    assert restored == [True, True]  # each discount starts from the best checkpoint's networks
    assert best["score"] == 0.35 and best["gamma"] == 0.8
    assert load_checkpoint(best_path)["gamma"] == 0.8
    # resumed, it is already trained at its last discount; with fewer retry discounts it cannot go on
    again = StageTrainer(DI, "H", cfg, tmp_path, evaluator=evaluator, resume=True)
    assert again.retries == 2 and float(again.loss.gamma) == pytest.approx(0.7)
    again.train()
    assert again.updates == 52
    with pytest.raises(ValueError, match="retry_gammas"):
        StageTrainer(DI, "H", algo(400, patience=3, retry_gammas=[0.8]), tmp_path, resume=True)


def test_a_retry_that_reaches_the_cap_without_improving_is_converged(tmp_path):
    """The retry's patience counts from its start, but its start is not an improvement: a stage
    whose retry reaches the cap without improving had converged."""
    evaluator, _ = scripted([0.1, 0.2, 0.3, 0.3, 0.3, 0.3, 0.3, 0.3])
    trainer = StageTrainer(DI, "H", algo(28, patience=3, retry_gammas=[0.8]), tmp_path, evaluator=evaluator)
    trainer.train()
    assert trainer.retries == 1 and trainer.updates == 28 and trainer.stop_reason == "budget"
    assert trainer.converged is True and trainer.improved_at == 12


def test_no_retry_without_the_stop_rule(tmp_path):
    """A stage that runs to its cap (``train.stop.patience`` null, as the paper's tuned files) never
    goes on at ``retry_gammas``."""
    evaluator, _ = scripted([0.5])
    cfg = algo(24, patience=None, retry_gammas=[0.8])
    trainer = StageTrainer(DI, "H", cfg, tmp_path, evaluator=evaluator)
    trainer.train()
    assert trainer.updates == 24 and trainer.retries == 0 and trainer.gamma == 0.95


def test_the_report_says_why_each_stage_stopped_and_at_which_discounts():
    lines = stage_stop_lines(
        {
            "stop_H": "budget",
            "converged_H": False,
            "updates_H": 12000,
            "stop_V": "patience",
            "updates_V": 11000,
            "discounts_V": [0.98, 0.95],
            "gamma_V": 0.95,
            "best_at_V": 9000,
            "stop_RA": "patience",
            "updates_RA": 9000,
            "discounts_RA": [0.98],
            "gamma_RA": 0.98,
        }
    )
    text = "\n".join(lines)
    assert "stage H: **not converged**" in text and "stage V: stopped at update 11000" in text
    assert "Its best checkpoint, the one used, is from update 9000" in text
    assert "It ran at gamma 0.98, then 0.95" in text and "the best was trained at gamma 0.95" in text
    assert text.count("It ran at") == 1  # stage RA ran at its first discount only
