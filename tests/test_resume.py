"""Exact resume (``algo.train.exact_resume``): an interrupted and resumed stage is the same run."""

from pathlib import Path

import pytest
import torch

from envs import get_problem
from ras_torchrl.config import load_group
from ras_torchrl.trainer import StageTrainer

CONF = Path(__file__).resolve().parents[1] / "conf"


def algo(updates: int, exact: bool, uniform: float = 0.0):
    cfg = load_group(CONF / "algo" / "ddpg.yaml")
    cfg.network.actor_hidden, cfg.network.critic_hidden = [16], [32]
    cfg.collector.update(num_envs=8, frames_per_batch=64, updates_per_batch=4, init_random_frames=128)
    # fresh states, when any, are the nearest the learned boundary (the default of stages V and RA)
    pool = 4 if uniform else 1
    cfg.stages.H.update(
        updates=updates, batch_size=32, episode_steps=6, uniform_fraction=uniform, uniform_pool=pool
    )
    cfg.train.update(eval_interval=10**6, checkpoint_interval=6, exact_resume=exact)
    return cfg


class Interrupt(Exception):
    pass


def interrupted_then_resumed(
    run_dir: Path, exact: bool, stop_at: int = 14, total: int = 24, uniform: float = 0.0
) -> StageTrainer:
    """Train to ``total`` updates, killed after ``stop_at`` (last checkpoint at 12, mid-batch)."""
    p = get_problem("double_integrator")
    first = StageTrainer(p, "H", algo(total, exact, uniform), run_dir, seed=3)
    update = first.learner.update

    def dying_update(batch, index):
        if index == stop_at:
            raise Interrupt
        return update(batch, index)

    first.learner.update = dying_update
    with pytest.raises(Interrupt):
        first.train()
    again = StageTrainer(p, "H", algo(total, exact, uniform), run_dir, seed=3, resume=True)
    assert again.updates == 12
    again.train()
    return again


@pytest.mark.parametrize("exact, uniform", [(True, 0.0), (False, 0.0), (True, 0.25)])
def test_exact_resume_is_the_same_run(tmp_path, exact, uniform):
    """With ``uniform_fraction`` too: the fresh states come from the RNG the checkpoint keeps, and
    their ranking from the networks it keeps."""
    torch.manual_seed(0)
    p = get_problem("double_integrator")
    straight = StageTrainer(p, "H", algo(24, exact, uniform), tmp_path / "a", seed=3)
    straight.train()
    resumed = interrupted_then_resumed(tmp_path / "b", exact, uniform=uniform)
    assert resumed.updates == straight.updates == 24
    same = [
        torch.equal(a, b)
        for a, b in zip(straight.nets.state_dict().values(), resumed.nets.state_dict().values())
    ]
    replayed = 32 - round(32 * uniform)  # batch_size 32: the rest of each batch is fresh
    assert straight.buffer.sample().shape[0] == replayed and straight.batch().shape[0] == 32
    if exact:
        assert all(same) and resumed.frames == straight.frames
        assert (tmp_path / "b" / "checkpoints" / "H_buffer" / "stamp.json").is_file()
    else:  # the buffer was refilled: a different (but complete) run
        assert not all(same) and not (tmp_path / "b" / "checkpoints" / "H_buffer").exists()


def test_a_checkpoint_with_entries_of_removed_options_still_resumes(tmp_path):
    """A last checkpoint of an older version (the averaged weights of ``algo.weight_average``, the
    learning rates left by ``algo.optim.lr_end_factor``) resumes on its online networks, at the
    configured rates, and its entries are not read."""
    p = get_problem("double_integrator")
    StageTrainer(p, "H", algo(12, False), tmp_path, seed=3).train()
    path = tmp_path / "checkpoints" / "H_last.pt"
    ckpt = torch.load(path, weights_only=False)
    online = {k: v.clone() for k, v in ckpt["networks"].items()}
    ckpt["weight_average"] = {"n_averaged": torch.tensor(12)}
    ckpt["networks"] = {k: v + 1 for k, v in online.items()}  # the averaged networks were the result
    for state in ckpt["optimizers"].values():
        for group in state["param_groups"]:
            group["lr"] *= 0.1
    torch.save(ckpt, path)
    more = StageTrainer(p, "H", algo(16, False), tmp_path, seed=3, resume=True)
    assert more.updates == 12
    for k, v in more.nets.state_dict().items():  # from the loss's entry: the online networks
        assert torch.equal(v, online[k]), k
    rates = {k: [g["lr"] for g in o.param_groups] for k, o in more.learner.optimizers.items()}
    cfg = algo(16, False).optim
    assert rates == {"critic": [cfg.critic_lr], "control": [cfg.actor_lr], "disturbance": [cfg.actor_lr]}
    more.train()
    assert more.updates == 16 and "weight_average" not in torch.load(path, weights_only=False)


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


def test_a_q_critic_learns_from_replayed_transitions_only(tmp_path):
    """``uniform_fraction`` is a value critic's: a Q critic needs stored actions, so it replays its
    whole batch (the default's share of fresh states does not refuse ``algo.critic=q``)."""
    cfg = algo(8, exact=False, uniform=0.5)
    cfg.critic = "q"
    trainer = StageTrainer(get_problem("double_integrator"), "H", cfg, tmp_path, seed=0)
    assert trainer.uniform == 0
    trainer.train()
    assert trainer.updates == 8 and trainer.batch().batch_size[0] == 32
