"""``algo.stages.<S>.failure_share``: the training score's failed rollouts feed the batches."""

import torch

from envs import get_problem
from ras_torchrl.data import TRANSITION_KEYS
from ras_torchrl.networks import StageNetworks
from ras_torchrl.trainer import FAILURE_POOL, StageTrainer
from ras_torchrl.verification.set_quality import MAX_FAILURES, TRUSTED_SUCCESS, SetEvaluator
from tests.test_resume import algo

NET = {"critic": "value", "actor_hidden": [16], "critic_hidden": [32], "activation": "silu"}


def test_the_training_score_keeps_the_states_of_its_failed_claims_only():
    """A critic that claims every state (constant 10) fails from most of them with untrained
    actors: the evaluator keeps states its failed rollouts visited, inside the constraint set and
    at most ``max_failures``. One that claims nothing has no failed claim, whatever its policy does."""
    torch.manual_seed(0)
    p = get_problem("double_integrator")
    evaluator = SetEvaluator(p, "RA", 0.0, n_states=200, steps=50, max_failures=3000)
    metrics = evaluator(StageNetworks(p, NET, init_value=10.0))
    assert metrics["ra_precision"] < 1.0
    failures = evaluator.failures
    assert failures is not None and 0 < len(failures) <= 3000 and failures.shape[-1] == p.state_dim
    assert (p.safety_margin(failures) > 0).all()
    assert len(torch.unique(failures, dim=0)) > 100  # many states of many rollouts, not one
    evaluator(StageNetworks(p, NET, init_value=-10.0))
    assert evaluator.failures is None


def test_a_score_whose_claims_hold_but_for_a_few_feeds_no_failures():
    """Failed claims are kept only where more than ``1 - TRUSTED_SUCCESS`` of the claims failed: a
    few failed starts at the boundary of a set whose claims hold are not replayed."""
    p = get_problem("double_integrator")
    evaluator = SetEvaluator(p, "V", 0.0, max_failures=MAX_FAILURES)
    states = p.sample(10 * 100, generator=torch.Generator().manual_seed(0)).reshape(10, 100, 2)
    gen = torch.Generator().manual_seed(0)
    few = int((1 - TRUSTED_SUCCESS) * 100)
    for n_failed, kept in ((few, False), (few + 1, True)):
        failed = torch.arange(100) < n_failed
        evaluator.keep_failures(states, failed, 100, gen)
        assert (evaluator.failures is not None) == kept
    inside = p.safety_margin(states[:, failed].reshape(-1, 2)) > 0
    assert len(evaluator.failures) == int(inside.sum())


def test_a_batch_draws_its_failure_share_from_the_failed_states(tmp_path):
    """With ``uniform_fraction`` 0.5 and ``failure_share`` 0.5 of batches of 32, 8 states of each
    batch come from ``trainer.failures`` once it holds any (with their margins), none before; the
    stage's evaluations are what fill it: it gathers the failures of every score that fed any, the
    newest ``FAILURE_POOL`` states."""
    p = get_problem("double_integrator")
    cfg = algo(20, False, uniform=0.5)
    cfg.stages.H.failure_share = 0.5
    cfg.train.eval_interval = 10
    evaluator = SetEvaluator(p, "H", 0.0, n_states=64, steps=20, max_failures=MAX_FAILURES)
    trainer = StageTrainer(p, "H", cfg, tmp_path, seed=0, evaluator=evaluator)
    sentinel = torch.tensor([[0.123, -0.456]])
    trainer.train()
    assert evaluator.failures is not None
    torch.testing.assert_close(trainer.failures[: len(evaluator.failures)], evaluator.failures)
    trainer.failures = None
    trainer.add_failures(sentinel)
    trainer.add_failures(None)  # a later score that fed none: the pool stays
    trainer.add_failures(torch.zeros(5, 2))  # a later one's: both kept, the newest first
    assert torch.equal(trainer.failures, torch.cat([torch.zeros(5, 2), sentinel]))
    trainer.add_failures(torch.ones(FAILURE_POOL, 2))  # the oldest drop out
    assert torch.equal(trainer.failures, torch.ones(FAILURE_POOL, 2))
    trainer.failures = None
    trainer.add_failures(sentinel)
    batch = trainer.batch()
    x = batch.get(TRANSITION_KEYS[0]).squeeze(1)
    at_sentinel = (x == sentinel).all(-1)
    assert batch.shape[0] == 32 and int(at_sentinel.sum()) == 8
    torch.testing.assert_close(
        batch.get(TRANSITION_KEYS[3]).squeeze(1)[at_sentinel], p.target_margin(sentinel).expand(8)
    )
    trainer.failures = None
    assert not (trainer.batch().get(TRANSITION_KEYS[0]).squeeze(1) == sentinel).all(-1).any()


def test_the_failed_states_resume_with_the_stage(tmp_path):
    """The last checkpoint keeps the pool, so a resumed stage draws from the same states."""
    p = get_problem("double_integrator")
    cfg = algo(4, False, uniform=0.5)
    cfg.stages.H.failure_share = 0.5
    trainer = StageTrainer(p, "H", cfg, tmp_path, seed=0)
    trainer.add_failures(p.sample(50, generator=torch.Generator().manual_seed(1)))
    trainer.save("last")
    resumed = StageTrainer(p, "H", cfg, tmp_path, seed=0, resume=True)
    torch.testing.assert_close(resumed.failures, trainer.failures)


def test_a_stage_keeps_the_failed_states_only_where_it_draws_on_them(tmp_path):
    """The pipeline's training score gathers failed states only for a stage whose batches draw on
    them: stage V at the user default, not stage H (``failure_share`` 0), not a stage V with
    ``failure_share`` 0, and not the paper's tuned stage V, which has no fresh states."""
    from ras_torchrl.pipeline import Pipeline
    from tests.test_pipeline import compose

    base = ["stage=H", "env=double_integrator", "eval.grid_reference=false"]
    problem = get_problem("double_integrator")
    user = Pipeline(compose([*base, "tuned=ddpg_custom"]), problem, tmp_path / "user")
    assert user.set_evaluator("V").max_failures > 0
    assert user.set_evaluator("H").max_failures == 0
    off = compose([*base, "tuned=ddpg_custom", "algo.stages.V.failure_share=0"])
    assert Pipeline(off, problem, tmp_path / "off").set_evaluator("V").max_failures == 0
    assert Pipeline(compose(base), problem, tmp_path / "tuned").set_evaluator("V").max_failures == 0
