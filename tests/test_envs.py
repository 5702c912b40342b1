"""PettingZoo and batched TorchRL envs: API, specs, resets, bad inputs and step-by-step parity."""

import numpy as np
import pytest
import torch
from pettingzoo.test import parallel_api_test
from tensordict import TensorDict
from torchrl.envs.libs.pettingzoo import PettingZooWrapper
from torchrl.envs.utils import check_env_specs, step_mdp

from envs import get_problem
from envs.parallel import make_parallel_env
from envs.torchrl_env import make_torchrl_env

NAMES = ["double_integrator", "harvester", "vtol"]


# ----------------------------------------------------------------- PettingZoo
@pytest.mark.parametrize("name", NAMES)
def test_parallel_api(name):
    parallel_api_test(make_parallel_env(name, max_steps=30), num_cycles=60)


def test_parallel_reset_infos_rewards_and_truncation():
    env = make_parallel_env("double_integrator", max_steps=3)
    obs, infos = env.reset(seed=0, options={"state": [0.5, 0.0]})
    assert env.agents == ["control", "disturbance"]
    np.testing.assert_allclose(obs["control"], [0.5, 0.0])
    assert infos["disturbance"]["target_margin"] == pytest.approx(0.5)
    assert infos["control"]["safety_margin"] == pytest.approx(1.5)
    for k in range(3):
        obs, rew, term, trunc, infos = env.step({"control": [0.0], "disturbance": [0.0]})
        assert rew["control"] == pytest.approx(min(0.5, 1.5)) and rew["disturbance"] == -rew["control"]
        assert not any(term.values()) and all(trunc.values()) == (k == 2)
    assert env.agents == []
    with pytest.raises(RuntimeError, match="reset"):
        env.step({"control": [0.0], "disturbance": [0.0]})


def test_parallel_clips_and_rejects_bad_input():
    env = make_parallel_env("double_integrator")
    env.reset(options={"state": [0.0, 0.0]})
    obs, *_ = env.step({"control": [100.0], "disturbance": [0.0]})
    np.testing.assert_allclose(obs["control"], [0.03, 0.3], rtol=1e-6)
    with pytest.raises(ValueError, match="agent 'disturbance'"):
        env.step({"control": [0.0], "disturbance": [float("nan")]})
    with pytest.raises(ValueError, match="agent 'control' must have 1 entries"):
        env.step({"control": [0.0, 1.0], "disturbance": [0.0]})
    with pytest.raises(ValueError, match="shape"):
        env.reset(options={"state": [0.0, 0.0, 0.0]})
    with pytest.raises(ValueError, match="non-finite"):
        env.reset(options={"state": [np.inf, 0.0]})
    with pytest.raises(ValueError, match="valid names"):
        make_parallel_env("nope")


def test_parallel_terminate_on_failure():
    env = make_parallel_env("double_integrator", terminate_on_failure=True)
    env.reset(options={"state": [1.95, 4.0]})  # drives into the obstacle at +3
    for _ in range(10):
        _, _, term, trunc, infos = env.step({"control": [3.0], "disturbance": [2.0]})
        if not env.agents:
            break
    assert all(term.values()) and not any(trunc.values())
    assert infos["control"]["safety_margin"] <= 0


# ----------------------------------------------------------------- TorchRL
@pytest.mark.parametrize("name", NAMES)
def test_torchrl_specs(name):
    env = make_torchrl_env(name, num_envs=8, max_steps=5, seed=0)
    check_env_specs(env)
    n = env.problem.state_dim
    td = env.rand_step(env.reset())
    assert td["control", "observation"].shape == (8, 1, n)
    assert td["disturbance", "action"].shape == (8, 1, env.problem.disturbance_dim)
    assert td["next", "control", "info", "target_margin"].shape == (8, 1)
    assert td["next", "disturbance", "reward"].shape == (8, 1, 1)
    assert td["next", "done"].shape == (8, 1)
    torch.testing.assert_close(td["next", "control", "reward"], -td["next", "disturbance", "reward"])


def test_torchrl_reset_to_states_and_errors():
    env = make_torchrl_env("harvester", num_envs=4)
    x = env.problem.sample(4, generator=torch.Generator().manual_seed(1))
    td = env.reset(TensorDict({"state": x}, [4]), set_state=True)
    torch.testing.assert_close(td["disturbance", "observation"][:, 0], x)
    torch.testing.assert_close(td["control", "info", "safety_margin"][:, 0], env.problem.safety_margin(x))
    assert not env.reset(TensorDict({"state": x}, [4]))["control", "observation"][:, 0].equal(x)
    with pytest.raises(ValueError, match="under the key 'state'"):
        env.reset(TensorDict({}, [4]), set_state=True)
    with pytest.raises(ValueError, match=r"shape \[4, 5\]"):
        env.reset(TensorDict({"state": torch.zeros(4, 3)}, [4]), set_state=True)
    x[2, 1] = float("nan")
    with pytest.raises(ValueError, match="non-finite reset state"):
        env.reset(TensorDict({"state": x}, [4]), set_state=True)
    td = env.reset()
    td["control", "action"] = torch.zeros(4, 1, 2)
    td["disturbance", "action"] = torch.full((4, 1, 1), float("inf"))
    with pytest.raises(ValueError, match="agent 'disturbance'"):
        env.step(td)
    with pytest.raises(ValueError, match="num_envs"):
        make_torchrl_env("harvester", num_envs=0)


def test_torchrl_per_env_truncation_and_partial_reset():
    env = make_torchrl_env("double_integrator", num_envs=3, max_steps=4, seed=0)
    td = env.reset()
    td["step_count"][0] = 2  # env 0 is two steps ahead
    start = td["control", "observation"].clone()
    dones = []
    for _ in range(3):
        td["control", "action"] = torch.zeros(3, 1, 1)
        td["disturbance", "action"] = torch.zeros(3, 1, 1)
        out, td = env.step_and_maybe_reset(td)
        dones.append(out["next", "truncated"][:, 0].tolist())
    assert dones == [[False, False, False], [True, False, False], [False, False, False]]
    # env 0 was reset after step 2; the others went on from their start states
    assert td["step_count"][:, 0].tolist() == [1, 3, 3]
    x1 = start[1:, 0, 0] + 3 * 0.1 * start[1:, 0, 1]
    torch.testing.assert_close(td["control", "observation"][1:, 0, 0], x1)


def test_torchrl_terminate_on_failure():
    env = make_torchrl_env("double_integrator", num_envs=2, max_steps=50, terminate_on_failure=True)
    td = env.reset(TensorDict({"state": torch.tensor([[1.95, 4.0], [-0.5, 0.0]])}, [2]), set_state=True)
    td["control", "action"] = torch.tensor([[[3.0]], [[0.0]]])
    td["disturbance", "action"] = torch.zeros(2, 1, 1)
    for _ in range(3):
        td = step_mdp(env.step(td), keep_other=True)
    assert td["terminated"][:, 0].tolist() == [True, False]
    assert td["control", "terminated"][0, 0, 0] and not td["truncated"].any()


@pytest.mark.parametrize("name", NAMES)
def test_parity_with_pettingzoo_wrapper(name):
    """PettingZooWrapper(parallel env) and the batched env agree step by step."""
    steps, n_envs = 12, 3
    gen = torch.Generator().manual_seed(7)
    problem = get_problem(name)
    x0 = problem.sample(n_envs, generator=gen)
    u = problem.sample_low.new_empty(steps, n_envs, problem.control_dim).uniform_(-1.5, 1.5, generator=gen)
    d = problem.sample_low.new_empty(steps, n_envs, problem.disturbance_dim).uniform_(
        -1.5, 1.5, generator=gen
    )
    u, d = u * problem.control_high, d * problem.disturbance_high  # some outside the boxes: clipped

    batched = make_torchrl_env(name, num_envs=n_envs, max_steps=steps)
    td_b = batched.reset(TensorDict({"state": x0}, [n_envs]), set_state=True)
    wrapped = [PettingZooWrapper(make_parallel_env(name, max_steps=steps)) for _ in range(n_envs)]
    td_w = [w.reset(options={"state": x0[i].numpy()}) for i, w in enumerate(wrapped)]
    keys = [
        ("control", "observation"),
        ("disturbance", "observation"),
        ("control", "info", "target_margin"),
        ("control", "info", "safety_margin"),
    ]
    for k in range(steps + 1):
        for i in range(n_envs):
            for key in keys:
                torch.testing.assert_close(td_b[key][i], td_w[i][key], atol=1e-5, rtol=1e-5)
        if k == steps:
            break
        td_b["control", "action"] = u[k].unsqueeze(1)
        td_b["disturbance", "action"] = d[k].unsqueeze(1)
        out_b = batched.step(td_b)
        for i, w in enumerate(wrapped):
            td_w[i]["control", "action"] = u[k, i].unsqueeze(0)
            td_w[i]["disturbance", "action"] = d[k, i].unsqueeze(0)
            out_w = w.step(td_w[i])
            for key in (
                ("control", "reward"),
                ("disturbance", "reward"),
                "done",
                "truncated",
                "terminated",
                ("control", "truncated"),
            ):
                torch.testing.assert_close(out_b["next", key][i], out_w["next", key], atol=1e-5, rtol=1e-5)
            td_w[i] = step_mdp(out_w)
        td_b = step_mdp(out_b)
