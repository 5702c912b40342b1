"""Exact resume (``algo.train.exact_resume``): an interrupted and resumed stage is the same run."""

from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf

from envs import get_problem
from ras_torchrl.trainer import StageTrainer

CONF = Path(__file__).resolve().parents[1] / "conf"


def algo(updates: int, exact: bool):
    cfg = OmegaConf.load(CONF / "algo" / "ddpg.yaml")
    cfg.network.actor_hidden, cfg.network.critic_hidden = [16], [32]
    cfg.collector.update(num_envs=8, frames_per_batch=64, updates_per_batch=4, init_random_frames=128)
    cfg.stages.H.update(updates=updates, batch_size=32, episode_steps=6)
    cfg.train.update(progress_bar=False, eval_interval=10**6, checkpoint_interval=6, exact_resume=exact)
    return cfg


class Interrupt(Exception):
    pass


def interrupted_then_resumed(run_dir: Path, exact: bool, stop_at: int = 14, total: int = 24) -> StageTrainer:
    """Train to ``total`` updates, killed after ``stop_at`` (last checkpoint at 12, mid-batch)."""
    p = get_problem("double_integrator")
    first = StageTrainer(p, "H", algo(total, exact), run_dir, seed=3)
    update = first.update

    def dying_update():
        if first.updates == stop_at:
            raise Interrupt
        return update()

    first.update = dying_update
    with pytest.raises(Interrupt):
        first.train()
    again = StageTrainer(p, "H", algo(total, exact), run_dir, seed=3, resume=True)
    assert again.updates == 12
    again.train()
    return again


@pytest.mark.parametrize("exact", [True, False])
def test_exact_resume_is_the_same_run(tmp_path, exact):
    torch.manual_seed(0)
    straight = StageTrainer(get_problem("double_integrator"), "H", algo(24, exact), tmp_path / "a", seed=3)
    straight.train()
    resumed = interrupted_then_resumed(tmp_path / "b", exact)
    assert resumed.updates == straight.updates == 24
    same = [
        torch.equal(a, b)
        for a, b in zip(straight.nets.state_dict().values(), resumed.nets.state_dict().values())
    ]
    if exact:
        assert all(same) and resumed.frames == straight.frames
        assert (tmp_path / "b" / "checkpoints" / "H_buffer" / "stamp.json").is_file()
    else:  # the buffer was refilled: a different (but complete) run
        assert not all(same) and not (tmp_path / "b" / "checkpoints" / "H_buffer").exists()
