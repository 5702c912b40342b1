"""wandb runs per sweep job, read back from their offline files; the sweep summary; logs off a
terminal; ``ras_torchrl.load`` and the example that uses it."""

import json

import numpy as np
import pytest
import torch
from cli import ROOT, TINY_NETS
from cli import run_cli as run
from wandb_offline import read_run

from ras_torchrl.logger import wandb_mode

FAST = [  # experiment=quick, smaller still (as tests/test_pipeline.py's TINY, with wandb)
    "experiment=quick",
    "env=double_integrator",
    "threads=1",
    *TINY_NETS,
    "algo.stages.H.updates=40",
    "algo.stages.V.updates=40",
    "algo.stages.RA.updates=40",
    "algo.train.eval_interval=20",
    "algo.train.checkpoint_interval=20",
    "algo.train.log_interval=10",
    "eval.n_inside=20",
    "eval.n_outside=20",
    "eval.steps=40",
    "eval.train_states=32",
    "eval.train_steps=20",
    "eval.grid.resolution=41",
    "eval.best_response.updates=20",
    "export.check_states=200",
]
#: logger.mode on the command line beats the WANDB_MODE=disabled that the CLI tests run under
WANDB = ["logger=wandb", "logger.mode=offline"]


def offline_runs(run_dir):
    return [read_run(d) for d in sorted((run_dir / "wandb").glob("offline-run-*"))]


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    """A 2-job multirun of stage=all with logger=wandb (the basic launcher)."""
    sweep_dir = tmp_path_factory.mktemp("sweep")
    run(["-m", *FAST, *WANDB, "stage=all", "seed=0,1", f"hydra.sweep.dir={sweep_dir}"])
    return sweep_dir


def test_wandb_mode_follows_one_rule():
    assert wandb_mode("offline", False, {}) == "offline"
    assert wandb_mode("offline", False, {"WANDB_MODE": "online"}) == "online"
    assert wandb_mode("offline", False, {"WANDB_MODE": "dryrun"}) == "offline"  # TorchRL's name
    assert wandb_mode("online", True, {"WANDB_MODE": "disabled"}) == "online"  # the command line wins
    with pytest.raises(ValueError, match="WANDB_MODE must be one of"):
        wandb_mode("offline", False, {"WANDB_MODE": "sometimes"})
    with pytest.raises(ValueError, match="logger.mode must be one of"):
        wandb_mode("sometimes", True, {})


def test_every_sweep_job_is_its_own_finished_wandb_run(sweep):
    jobs = sorted(d for d in sweep.iterdir() if (d / "metrics.json").is_file())
    assert [d.name for d in jobs] == ["0_seed=0", "1_seed=1"]  # the sub-directories say what they hold
    runs = [r for d in jobs for r in offline_runs(d)]
    assert len(runs) == 2
    assert [r["name"] for r in runs] == ["double_integrator_all_s0", "double_integrator_all_s1"]
    assert {r["group"] for r in runs} == {sweep.name}
    assert len({r["id"] for r in runs}) == 2
    for job, r in zip(jobs, runs):
        assert r["exit_code"] == 0, "the run is finished when its job ends"
        assert r["job_type"] == "all" and "double_integrator" in r["tags"]
        metrics = json.loads((job / "metrics.json").read_text())
        for claim in ("ras_accuracy", "ras_accuracy_strongest", "ras_iou_vs_grid", "score_V"):
            assert r["summary"][claim] == pytest.approx(metrics[claim])
        assert {"update", "H/loss_value", "V/eval/score", "RA/updates_per_second"} <= r["history_keys"]
        assert r["images"], "the figures are logged as images"
        assert r["tables"], "the counterexamples are logged as a table"
        assert json.loads((job / "wandb_run.json").read_text())["all"] == r["id"]


def test_the_sweep_summary_gives_mean_and_error_over_seeds(sweep):
    summary = json.loads((sweep / "summary.json").read_text())
    (setting,) = summary["settings"]  # only the seed varies
    accuracy = setting["figures"]["ras_accuracy"]
    values = [
        json.loads((sweep / d / "metrics.json").read_text())["ras_accuracy"] for d in ("0_seed=0", "1_seed=1")
    ]
    assert accuracy["n"] == 2 and accuracy["mean"] == pytest.approx(np.mean(values))
    assert accuracy["stderr"] == pytest.approx(np.std(values, ddof=1) / np.sqrt(2))
    assert "| ras_accuracy |" in (sweep / "summary.md").read_text()


@pytest.mark.parametrize("launcher", ["joblib", "local"])  # local: submitit's processes
def test_wandb_runs_of_other_launchers_are_finished_and_named(tmp_path, launcher):
    run(
        [
            "-m",
            *FAST,
            *WANDB,
            "stage=H",
            "seed=0,1",
            f"hydra/launcher={launcher}",
            f"hydra.sweep.dir={tmp_path}",
        ]
    )
    runs = [r for d in sorted(tmp_path.glob("*_seed=*")) for r in offline_runs(d)]
    assert [r["name"] for r in runs] == ["double_integrator_H_s0", "double_integrator_H_s1"]
    assert [r["exit_code"] for r in runs] == [0, 0] and {r["group"] for r in runs} == {tmp_path.name}


def test_resume_continues_the_same_wandb_run(tmp_path):
    args = [*FAST, *WANDB, "stage=H", f"hydra.run.dir={tmp_path}"]
    run([*args, "algo.stages.H.updates=20"])
    run([*args, "algo.stages.H.updates=40", "resume=true"])
    runs = offline_runs(tmp_path)
    assert len(runs) == 2 and runs[0]["id"] == runs[1]["id"], "resume=true should continue the wandb run"
    assert all(r["exit_code"] == 0 for r in runs) and runs[0]["group"] == tmp_path.name


def test_a_run_that_fails_is_finished_with_exit_code_1(tmp_path):
    from omegaconf import OmegaConf

    from ras_torchrl.logger import make_logger

    cfg = OmegaConf.create({"name": "wandb", "mode": "offline", "project": "test", "group": None, "tags": []})
    with (
        pytest.raises(RuntimeError, match="planted"),
        make_logger(cfg, tmp_path, "run", {"a": 1}, mode_on_command_line=True) as logger,
    ):
        logger.log_scalars("H", {"loss_value": 1.0}, 10)
        raise RuntimeError("planted")
    (r,) = offline_runs(tmp_path)
    assert r["exit_code"] == 1 and "H/loss_value" in r["history_keys"]


def test_logs_off_a_terminal_have_no_bar_refreshes_and_a_line_per_evaluation(tmp_path):
    proc = run([*FAST, "logger=none", "stage=H", f"hydra.run.dir={tmp_path}"])  # stdout/stderr: pipes
    text = proc.stdout + proc.stderr
    assert "\r" not in text, "progress bars should turn themselves off when the output is not a terminal"
    lines = [line for line in text.splitlines() if "stage H: update" in line]
    assert len(lines) == 2 and "upd/s" in lines[0] and "score" in lines[0] and "left" in lines[0]


def test_load_gives_pi_ras_and_the_stage_values(sweep):
    import ras_torchrl
    from ras_torchrl.policy import SwitchingPolicy

    run_dir = sweep / "0_seed=0"
    trained = ras_torchrl.load(run_dir)
    assert trained.problem.name == "double_integrator"
    x = trained.problem.sample(64, torch.Generator().manual_seed(0)).numpy()
    u = trained.pi_ras(x)
    assert isinstance(u, np.ndarray) and u.shape == (64, trained.problem.control_dim)
    assert trained.pi_ras(x[0]).shape == (trained.problem.control_dim,)
    policy = SwitchingPolicy.from_run_dir(trained.problem, run_dir)
    with torch.no_grad():
        assert np.allclose(u, policy(torch.as_tensor(x)).numpy(), atol=1e-6)
    hg = trained.H_g(torch.as_tensor(x))
    assert isinstance(hg, torch.Tensor) and hg.shape == (64,)
    h, v = trained.H(x), trained.V(x)
    assert h.shape == v.shape == (64,) and np.all(np.isfinite(h)) and np.all(np.isfinite(v))
    assert np.array_equal(
        hg.numpy() > 0, (h >= 0) & (trained.problem.target_margin(torch.as_tensor(x)) > 0).numpy()
    )
    states, success = trained.rollout(x[:8], adversary="bang_bang", steps=30)
    assert states.shape == (31, 8, trained.problem.state_dim) and success.shape == (8,)
    with pytest.raises(ValueError, match="unknown adversary"):
        trained.rollout(x[:8], adversary="hurricane")
    with pytest.raises(ValueError, match="shape"):
        trained.pi_ras(x[:, :1])


def test_example_loads_a_run_and_plots_a_rollout(sweep, tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(ROOT))
    from examples.load_and_rollout import main

    out = tmp_path / "rollout.png"
    rate = main(
        [
            str(sweep / "1_seed=1"),
            "--adversary",
            "bang_bang",
            "--starts",
            "4",
            "--steps",
            "30",
            "--out",
            str(out),
        ]
    )
    assert out.is_file() and out.stat().st_size > 10_000 and 0.0 <= rate <= 1.0


def test_export_json_names_the_inputs_and_outputs(sweep):
    info = json.loads((sweep / "0_seed=0" / "export" / "export.json").read_text())
    import ras_torchrl
    from envs import get_problem

    p = get_problem("double_integrator")
    assert info["state_names"] == list(p.state_names)
    assert info["control_names"] == list(p.control_names)
    assert info["disturbance_names"] == list(p.disturbance_names)
    assert info["ras_torchrl"] == ras_torchrl.__version__ and info["onnx_opset"] >= 18


def test_load_finds_a_relative_checkpoint_from_another_directory(tmp_path, monkeypatch):
    from omegaconf import OmegaConf

    from ras_torchrl.trained import _source

    run_dir, started = tmp_path / "run", tmp_path / "started_here"
    (started / "outputs" / "h").mkdir(parents=True)
    (run_dir / ".hydra").mkdir(parents=True)
    OmegaConf.save({"hydra": {"runtime": {"cwd": str(started)}}}, run_dir / ".hydra" / "hydra.yaml")
    monkeypatch.chdir(tmp_path)  # not where the run was started
    assert _source("outputs/h", run_dir) == started / "outputs" / "h"
    assert _source(None, run_dir) == run_dir
