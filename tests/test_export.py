"""The exported controller (``stage=export``): ONNX and ``torch.export`` files against the Python
``pi_RAS``, checked here independently of the export's own check."""

import numpy as np
import onnxruntime
import pytest
import torch

from envs import get_problem
from ras_torchrl.export import ExportError, export_policy, parity_states, python_batch_noise
from ras_torchrl.networks import StageNetworks
from ras_torchrl.policy import SwitchingPolicy

NETS = {"critic": "value", "actor_hidden": [32, 32], "critic_hidden": [64, 64], "activation": "silu"}


def random_policy(problem, seed=0, corners=0):
    """Untrained stages whose H is positive on part of T, so the switch takes both branches;
    ``corners``: their policies a lookahead over the box corners (``network.corners``)."""
    torch.manual_seed(seed)
    config = {**NETS, "corners": corners}
    h, v = (StageNetworks(problem, config).eval().requires_grad_(False) for _ in range(2))
    for nets in (h, v):
        last = nets.critic.module.net[-1]
        torch.nn.init.normal_(last.weight, std=0.5)
    # H > 0 on about half of T (calibrated on states the checks do not use: no exact zeros there)
    inside_t = parity_states(SwitchingPolicy(problem, h, v, 0.0), 2000, seed + 100)[:1000]
    h.critic.module.net[-1].bias -= h.value()(inside_t).median()
    return SwitchingPolicy(problem, h, v, 0.0)


# harvester: an angle; with corners, the lookahead through the dynamics is in the exported graph
@pytest.mark.parametrize(
    "problem_name, corners", [("double_integrator", 0), ("harvester", 0), ("harvester", 4)]
)
def test_exported_policy_matches_python_on_both_sides_of_the_switch(tmp_path, problem_name, corners):
    problem = get_problem(problem_name)
    policy = random_policy(problem, corners=corners)
    info = export_policy(policy, tmp_path, check_states=2000)
    assert info["parity_states"]["pi_H_side"] > 0 and info["parity_states"]["pi_V_side"] > 0
    x = parity_states(policy, 10_000, seed=1)  # other states than the export's own check
    hg = policy.hg(x)
    assert (hg > 0).sum() > 100 and (hg <= 0).sum() > 100
    with torch.no_grad():
        action = policy(x).numpy()
        h_ref = policy.h_value(x).squeeze(-1).numpy()
    session = onnxruntime.InferenceSession(str(tmp_path / "pi_ras.onnx"), providers=["CPUExecutionProvider"])
    (onnx_action,) = session.run(None, {"state": x.numpy()})
    assert onnx_action.shape == action.shape and np.abs(onnx_action - action).max() <= 1e-5
    session = onnxruntime.InferenceSession(str(tmp_path / "values.onnx"), providers=["CPUExecutionProvider"])
    h, h_g, v = session.run(None, {"state": x.numpy()})
    assert np.abs(h - h_ref).max() <= 1e-5 and np.abs(h_g - hg.numpy()).max() <= 1e-5
    assert np.abs(v - policy.v_nets.value()(x).squeeze(-1).numpy()).max() <= 1e-5

    program = torch.export.load(str(tmp_path / "pi_ras.pt2")).module()
    with torch.no_grad():
        assert torch.equal(program(x), policy(x))
        assert program(x[:1]).shape == (1, problem.control_dim)  # dynamic batch, one state too
    (one,) = onnxruntime.InferenceSession(str(tmp_path / "pi_ras.onnx")).run(None, {"state": x[:1].numpy()})
    assert one.shape == (1, problem.control_dim)


def test_an_export_that_does_not_match_fails_after_writing_its_figures(tmp_path):
    problem = get_problem("double_integrator")
    with pytest.raises(ExportError, match="differ from the Python policy"):
        export_policy(
            random_policy(problem), tmp_path, formats=("torch_export",), check_states=100, tolerance=-1
        )
    assert (tmp_path / "export.json").is_file() and (tmp_path / "pi_ras.pt2").is_file()


def test_unknown_format_is_refused_before_any_work(tmp_path):
    with pytest.raises(ValueError, match="unknown or empty"):
        export_policy(random_policy(get_problem("double_integrator")), tmp_path / "out", formats=("tflite",))
    assert not (tmp_path / "out").exists()


def test_noise_floor_is_measured_inside_and_outside_the_target():
    """The noise floor of ``export.json`` samples both halves of the parity states: pi_H's states
    inside T and pi_V's in the box (on T alone it missed the larger noise of pi_V's side)."""
    problem = get_problem("double_integrator")
    policy = random_policy(problem)
    x = parity_states(policy, 4000, seed=2)
    with torch.no_grad():
        batched = policy(x).numpy()
        noise, idx = python_batch_noise(policy, x, batched)
    in_t = problem.target_margin(x[idx]) > 0
    assert 0.3 < in_t.float().mean() < 0.7
    assert 0.0 <= noise < 1e-4
