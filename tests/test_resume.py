"""Exact resume (``algo.train.exact_resume``): an interrupted and resumed stage is the same run."""

from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf

from envs import get_problem
from ras_torchrl.trainer import StageTrainer

CONF = Path(__file__).resolve().parents[1] / "conf"


def algo(updates: int, exact: bool, weight_average: float = 0.0):
    cfg = OmegaConf.load(CONF / "algo" / "ddpg.yaml")
    cfg.weight_average = weight_average
    cfg.network.actor_hidden, cfg.network.critic_hidden = [16], [32]
    cfg.collector.update(num_envs=8, frames_per_batch=64, updates_per_batch=4, init_random_frames=128)
    cfg.stages.H.update(updates=updates, batch_size=32, episode_steps=6)
    cfg.train.update(progress_bar=False, eval_interval=10**6, checkpoint_interval=6, exact_resume=exact)
    return cfg


class Interrupt(Exception):
    pass


def interrupted_then_resumed(
    run_dir: Path, exact: bool, stop_at: int = 14, total: int = 24, weight_average: float = 0.0
) -> StageTrainer:
    """Train to ``total`` updates, killed after ``stop_at`` (last checkpoint at 12, mid-batch)."""
    p = get_problem("double_integrator")
    first = StageTrainer(p, "H", algo(total, exact, weight_average), run_dir, seed=3)
    update = first.update

    def dying_update():
        if first.updates == stop_at:
            raise Interrupt
        return update()

    first.update = dying_update
    with pytest.raises(Interrupt):
        first.train()
    again = StageTrainer(p, "H", algo(total, exact, weight_average), run_dir, seed=3, resume=True)
    assert again.updates == 12
    again.train()
    return again


@pytest.mark.parametrize("exact, weight_average", [(True, 0.0), (False, 0.0), (True, 0.9)])
def test_exact_resume_is_the_same_run(tmp_path, exact, weight_average):
    torch.manual_seed(0)
    p = get_problem("double_integrator")
    straight = StageTrainer(p, "H", algo(24, exact, weight_average), tmp_path / "a", seed=3)
    straight.train()
    resumed = interrupted_then_resumed(tmp_path / "b", exact, weight_average=weight_average)
    assert resumed.updates == straight.updates == 24
    same = [  # the online networks and, with weight averaging, the averaged ones (the result)
        torch.equal(a, b)
        for one, other in ((straight.nets, resumed.nets), (straight.result, resumed.result))
        for a, b in zip(one.state_dict().values(), other.state_dict().values())
    ]
    if exact:
        assert all(same) and resumed.frames == straight.frames
        assert (tmp_path / "b" / "checkpoints" / "H_buffer" / "stamp.json").is_file()
    else:  # the buffer was refilled: a different (but complete) run
        assert not all(same) and not (tmp_path / "b" / "checkpoints" / "H_buffer").exists()


def test_weight_average_is_the_moving_average_of_the_online_networks(tmp_path):
    """``algo.weight_average``: after every update W_avg <- d W_avg + (1 - d) W; the averaged
    networks are what the checkpoints hold, the evaluator sees, and the next stages load."""
    decay = 0.8
    trainer = StageTrainer(get_problem("double_integrator"), "H", algo(10, False, decay), tmp_path, seed=3)
    trainer.evaluator = lambda nets: {"score": float(nets is trainer.result)}
    trainer.cfg.train.eval_interval = 5
    expected, update = None, trainer.update

    def tracked_update():
        nonlocal expected
        out = update()
        online = {k: v.clone() for k, v in trainer.nets.state_dict().items()}
        if expected is None:
            expected = online
        else:
            expected = {k: decay * expected[k] + (1 - decay) * online[k] for k in online}
        return out

    trainer.update = tracked_update
    trainer.train()
    result = trainer.result.state_dict()
    for k, v in expected.items():
        torch.testing.assert_close(result[k], v)
    assert not all(torch.equal(result[k], v) for k, v in trainer.nets.state_dict().items())
    assert trainer.last_metrics == {"score": 1.0, "online_score": 0.0}  # both were evaluated
    saved = torch.load(tmp_path / "checkpoints" / "H_last.pt")["networks"]
    assert all(torch.equal(saved[k], v) for k, v in result.items())


def test_a_stage_network_key_overrides_algo_network_for_that_stage_only(tmp_path):
    """``algo.stages.<S>.network``: its non-null keys replace ``algo.network``'s for stage S."""
    cfg = algo(2, False)
    cfg.stages.H.network.asinh_scale = 0.05
    p = get_problem("double_integrator")
    trainer = StageTrainer(p, "H", cfg, tmp_path, seed=3)
    assert trainer.nets.config["asinh_scale"] == 0.05 and trainer.nets.config["critic_hidden"] == [32]
    assert trainer.nets.critic.module.output.scale == 0.05
    assert torch.load(trainer.save())["network_config"]["asinh_scale"] == 0.05
    cfg.stages.H.network.asinh_scale = None  # null: algo.network's
    assert StageTrainer(p, "H", cfg, tmp_path / "b", seed=3).nets.config["asinh_scale"] == 0.0


def test_resuming_a_finished_stage_with_more_updates_trains_on(tmp_path):
    p = get_problem("double_integrator")
    StageTrainer(p, "H", algo(12, False), tmp_path, seed=3).train()
    same = StageTrainer(p, "H", algo(12, False), tmp_path, seed=3, resume=True)
    same.train()
    assert same.updates == 12  # already trained
    more = StageTrainer(p, "H", algo(20, False), tmp_path, seed=3, resume=True)
    assert more.done and more.updates == 12
    more.train()
    assert more.done and more.updates == 20
    assert torch.load(tmp_path / "checkpoints" / "H_last.pt")["counters"]["updates"] == 20
