"""End to end through Hydra: tiny runs of the pipeline, resume after SIGKILL, sweeps, bad configs."""

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from cli import TINY_NETS
from cli import run_cli as run
from tensordict.nn import TensorDictModule

from envs import get_problem
from envs.torchrl_env import make_torchrl_env
from ras_torchrl.checkpoint import load_checkpoint, save_checkpoint, stage_checkpoint_path
from ras_torchrl.networks import CONTROL_ACTION, CONTROL_OBS
from ras_torchrl.policy import SwitchingPolicy

ROOT = Path(__file__).resolve().parents[1]
TINY = [  # experiment=quick, smaller still
    "experiment=quick",
    "env=double_integrator",
    "logger=none",
    "threads=1",
    *TINY_NETS,
    "algo.stages.H.updates=60",
    "algo.stages.V.updates=60",
    "algo.stages.RA.updates=60",
    "algo.train.eval_interval=30",
    "algo.train.checkpoint_interval=20",
    "progress_bar=false",
    "eval.n_inside=20",
    "eval.n_outside=20",
    "eval.steps=50",
    "eval.train_states=32",
    "eval.train_steps=20",
    "eval.grid.resolution=41",
]


def test_stage_all_writes_checkpoints_metrics_and_grid_values(tmp_path):
    run([*TINY, "stage=all", "algo.stages.V.gamma=0.99", f"hydra.run.dir={tmp_path}"])
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    for key in (
        "ras_accuracy",
        "ras_success_rate",
        "ra_success_rate",
        "ra_reach_rate",
        "train_seconds_H",
        "train_seconds_V",
        "train_seconds_RA",
        "as_iou_vs_grid",
        "ras_iou_vs_grid",
        "ras_accuracy_bang_bang",
        "ras_accuracy_worst_case",
        "ra_success_rate_worst_case",
        "ras_accuracy_best_response",
        "ras_success_rate_gradient",
        "ras_accuracy_strongest",
        "ras_success_rate_strongest",
        "ra_success_rate_strongest",
        "grid_overclaim_share",
        "grid_overclaim_falsified_strongest",
        "grid_inside_failure_rate_gradient",
        "grid_missed_share",
        "grid_outside_success_strongest",
    ):
        assert key in metrics, key
        assert metrics[key] is None or 0 <= metrics[key] <= (1 if "seconds" not in key else 1e4)
    # the falsifier's counts per step never fall; pi_RAS is worse than RA from a count of inside starts
    counts = metrics["ras_gradient_search_falsified"]  # empty when the learned adversary falsified all
    assert counts == sorted(counts) and all(
        c <= metrics["eval_n_inside"] + metrics["eval_n_outside"] for c in counts
    )
    assert 0 <= metrics["ras_fails_where_ra_succeeds_strongest"] <= metrics["eval_n_inside"]
    assert metrics["updates_H"] == metrics["updates_V"] == 60
    assert {s: Path(p).name for s, p in metrics["eval_sources"].items()} == {
        s: f"{s}_best.pt" for s in ("H", "V", "RA")
    }  # the checkpoints the evaluation used
    for stage in ("H", "V", "RA"):
        for which in ("last", "best"):
            ckpt = load_checkpoint(
                tmp_path / "checkpoints" / f"{stage}_{which}.pt", "double_integrator", stage
            )
            assert set(ckpt["networks"]) and ckpt["network_config"]["critic"] == "value"
            assert ckpt["gamma"] == (0.99 if stage == "V" else 0.95)  # per-stage discount
        best = load_checkpoint(tmp_path / "checkpoints" / f"{stage}_best.pt", "double_integrator", stage)
        assert metrics[f"best_at_{stage}"] == best["best_at"] == best["counters"]["updates"]
    values = np.load(tmp_path / "values.npz")
    assert values["H"].shape == values["V"].shape == (41, 41)
    in_target = np.abs(values["axis_0"])[:, None] < 1
    assert ((values["H_g"] > 0) == ((values["H_margin"] >= 0) & in_target)).all()
    assert (values["H"] <= 0).all() and (values["H"] == np.minimum(values["H_margin"], 0)).all()
    assert (tmp_path / "config.yaml").is_file() and (tmp_path / "sets.png").stat().st_size > 10_000
    # every adversary's counterexamples as plain tensors, and the run's report
    found = torch.load(tmp_path / "counterexamples.pt", weights_only=True)
    assert found["adversaries"] == ["learned", "bang_bang", "worst_case", "best_response", "gradient"]
    assert found["ras"]["strongest"]["disturbances"].shape[1:] == (50, 1)
    report = (tmp_path / "report.md").read_text()
    assert "| strongest |" in report and "logger=none" in report  # no CSV logs: no learning curves
    # policy or value: the misses of the learned set rolled out with and without the lookahead
    assert 0 <= metrics["policy_gap_misses"] <= 1 and "### Policy or value" in report
    assert metrics["policy_gap_starts"] == 0 or 0 <= metrics["policy_gap_lookahead"] <= 1
    # the exported controller: both formats of pi_RAS and of the values, checked at export
    info = json.loads((tmp_path / "export" / "export.json").read_text())
    assert set(info["files"]) == {f"{n}_{f}" for n in ("pi_ras", "values") for f in ("onnx", "torch_export")}
    assert all(err <= 1e-5 for outs in info["parity"].values() for err in outs.values())
    # stage=export again in the run directory: one format, and the training config is kept
    run([*TINY, "stage=export", "export.formats=[torch_export]", f"hydra.run.dir={tmp_path}"])
    info = json.loads((tmp_path / "export" / "export.json").read_text())
    assert set(info["files"]) == {"pi_ras_torch_export", "values_torch_export"}
    files = sorted(p.name for p in (tmp_path / "export").iterdir())
    assert files == ["export.json", "pi_ras.pt2", "values.pt2"]  # the earlier .onnx files are gone
    from omegaconf import OmegaConf

    assert OmegaConf.load(tmp_path / "config.yaml").stage == "all"
    assert OmegaConf.load(tmp_path / "config_export.yaml").stage == "export"
    # stage=eval again without the diagnostic: the earlier evaluation's policy_gap_* figures go
    run([*TINY, "stage=eval", "eval.policy_gap=0", "eval.adversaries=[]", f"hydra.run.dir={tmp_path}"])
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert not [k for k in metrics if k.startswith("policy_gap_")]
    assert "### Policy or value" not in (tmp_path / "report.md").read_text()
    # stage=certify in the run directory: the certificate's files, metrics and report section
    run([*TINY, "stage=certify", "certify.cells=1024", "certify.splits=1", "certify.samples=5000",
         f"hydra.run.dir={tmp_path}"])  # fmt: skip
    cert = json.loads((tmp_path / "certificate" / "certificate.json").read_text())
    assert cert["cells_per_dim"] == [64, 64] and 0 <= cert["certified_fraction"] <= 1
    boxes = np.load(tmp_path / "certificate" / "boxes.npz")
    assert set(np.unique(boxes["status"])) <= {-1, 0, 1} and (boxes["lower"] < boxes["upper"]).all()
    assert np.isclose((boxes["status"] == 1).sum() * 100 / 4096, cert["certified_volume"])
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["certificate_certified_fraction"] == cert["certified_fraction"]
    assert "### Certified" in (tmp_path / "report.md").read_text()
    assert (tmp_path / "certificate" / "certificate.png").is_file()
    assert OmegaConf.load(tmp_path / "config_certify.yaml").stage == "certify"
    # the same run by tubes from start boxes: their files, metrics and report section
    run([*TINY, "stage=certify", "certify.method=tubes", "certify.tubes.starts=12", "certify.samples=5000",
         f"hydra.run.dir={tmp_path}"])  # fmt: skip
    cert = json.loads((tmp_path / "certificate" / "certificate.json").read_text())
    assert cert["method"] == "tubes" and cert["steps"] == 50 and cert["starts"] <= 12
    assert 0 <= cert["certified_fraction"] <= cert["horizon_fraction"] <= 1
    boxes = np.load(tmp_path / "certificate" / "boxes.npz")
    assert boxes["lower"].shape == (cert["starts"], 2) and (boxes["lower"] < boxes["upper"]).all()
    assert set(np.unique(boxes["status"])) <= {-1, 0, 1} and boxes["median_width"].shape == (51, 2)
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["certificate_method"] == "tubes" and "certificate_cells" not in metrics
    assert "Tubes from" in (tmp_path / "report.md").read_text()
    # the switching policy, rebuilt from the run directory, acts on the env's TensorDicts
    problem = get_problem("double_integrator")
    pi = SwitchingPolicy.from_run_dir(problem, tmp_path)
    env = make_torchrl_env("double_integrator", num_envs=8)
    td = TensorDictModule(pi, in_keys=[CONTROL_OBS], out_keys=[CONTROL_ACTION])(env.reset())
    assert td["control", "action"].shape == (8, 1, 1)
    assert (td["control", "action"].abs() <= 3).all()


def test_stage_all_without_a_grid_reference_on_vtol(tmp_path):
    """18-D: set quality from rollouts while training, no grid files."""
    run([*TINY, "env=vtol", "stage=all", "certify.after_all=true", "certify.tubes.starts=8",
         f"hydra.run.dir={tmp_path}"])  # fmt: skip
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["certificate_method"] == "tubes"  # certify.method=auto: 18-D is above max_dim
    assert 0 <= metrics["ras_accuracy"] <= 1
    # a tiny model may learn an empty RAS set: no inside starts, no Claim 3 rates (None)
    if metrics["eval_n_inside"] == 0:
        assert metrics["ra_reach_rate"] is None and metrics["ras_success_rate"] is None
    else:
        assert 0 <= metrics["ra_reach_rate"] <= 1 and 0 <= metrics["ras_success_rate"] <= 1
    assert "as_predicted_fraction" in metrics and "as_iou_vs_grid" not in metrics
    assert not (tmp_path / "values.npz").exists() and (tmp_path / "sets.png").is_file()


def test_tabular_algo_through_hydra(tmp_path):
    """``algo=tabular``: the grid solution of the double integrator, its files and Claim 1's order."""
    run(
        [
            "algo=tabular",
            "env=double_integrator",
            "algo.resolution=41",
            "progress_bar=false",
            "threads=1",
            f"hydra.run.dir={tmp_path}",
        ]
    )
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert all(m["converged"].values()) and m["resolution"] == [41, 41]
    # AS inside T, RAS ⊇ AS, RA ⊇ RAS (in theory RAS ⊆ RA), all within the safe set
    assert 0 < m["as_volume"] <= m["target_volume"]
    assert m["as_volume"] <= m["ras_volume"] <= m["ra_volume"] <= m["safe_volume"]
    # a coarse grid, close to the exact polygons of the continuous-time problem
    assert abs(m["as_volume"] - m["oracle_as_volume"]) < 0.25 * m["oracle_as_volume"]
    assert abs(m["ras_volume"] - m["oracle_ras_volume"]) < 0.1 * m["oracle_ras_volume"]
    assert m["clbf_inside_ras"] and m["clbf_volume"] < m["ras_volume"]
    assert m["trajectory"]["ras_task_success"]
    values = np.load(tmp_path / "values.npz")
    assert values["V"].shape == (41, 41) and np.isfinite(values["V"]).all()
    for png in ("values_H_Hg.png", "ras_set.png", "ra_vs_ras.png"):
        assert (tmp_path / png).stat().st_size > 0


def test_tabular_without_a_certified_clbf(tmp_path):
    """Constants where no LQR design certifies a CLBF: the grid solution still arrives, with a
    warning and an empty CLBF set, instead of a failed run."""
    run(
        [
            "algo=tabular",
            "env=double_integrator",
            "+env.overrides.u_max=2.5",
            "+env.overrides.dt=0.05",
            "algo.resolution=41",
            "progress_bar=false",
            "threads=1",
            f"hydra.run.dir={tmp_path}",
        ]
    )
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["clbf_volume"] == 0.0 and m["clbf_lqr_weights"] is None and "clbf_inside_ras" not in m
    assert 0 < m["ras_volume"] and m["oracle_ras_volume"] > 0
    assert "no LQR design" in (tmp_path / "ras_torchrl.log").read_text()


def test_stage_v_needs_a_matching_h_checkpoint(tmp_path):
    proc = run([*TINY, "stage=V", f"hydra.run.dir={tmp_path / 'v'}"], check=False)
    assert proc.returncode != 0 and "needs a trained stage H" in proc.stderr
    run([*TINY, "stage=H", "algo.stages.H.updates=20", f"hydra.run.dir={tmp_path / 'h'}"])
    proc = run(
        [
            *TINY,
            "stage=V",
            "env=harvester",
            f"h_checkpoint={tmp_path / 'h'}",
            f"hydra.run.dir={tmp_path / 'hv'}",
        ],
        check=False,
    )
    assert proc.returncode != 0 and "not 'harvester'" in proc.stderr
    proc = run(  # the same problem with other constants
        [
            *TINY,
            "stage=V",
            "+env.overrides.d_max=1.0",
            f"h_checkpoint={tmp_path / 'h'}",
            f"hydra.run.dir={tmp_path / 'hd'}",
        ],
        check=False,
    )
    assert proc.returncode != 0 and "with d_max=2.0 (configured: 1.0)" in proc.stderr, proc.stderr[-2000:]
    run(
        [
            *TINY,
            "stage=V",
            "algo.stages.V.updates=20",
            f"h_checkpoint={tmp_path / 'h'}",
            f"hydra.run.dir={tmp_path / 'v'}",
        ]
    )
    assert (tmp_path / "v" / "checkpoints" / "V_best.pt").is_file()


def test_resume_after_sigkill_loses_no_progress(tmp_path):
    args = [*TINY, "stage=H", "algo.stages.H.updates=400", f"hydra.run.dir={tmp_path}"]
    env = {**os.environ, "WANDB_MODE": "disabled", "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "ras_torchrl", *args],
        cwd=ROOT,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    last = tmp_path / "checkpoints" / "H_last.pt"
    deadline = time.time() + 240
    at_kill = 0
    while time.time() < deadline and proc.poll() is None:
        if last.is_file():
            try:
                at_kill = load_checkpoint(last)["counters"]["updates"]
            except Exception:  # being replaced right now: try again
                at_kill = 0
            if at_kill >= 100:
                break
        time.sleep(0.2)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert 100 <= at_kill < 400, "the run should have been killed mid-training"
    torch_rng_at_kill = load_checkpoint(last)["rng"]["torch"]
    out = run([*args, "resume=true"])
    text = out.stdout + out.stderr
    resumed_from = int(text.split("resumed at update ")[1].split()[0])
    assert resumed_from >= at_kill
    final = load_checkpoint(last)
    assert final["counters"]["updates"] == 400 and final["done"]
    assert not torch.equal(final["rng"]["torch"], torch_rng_at_kill)
    # a finished stage is not trained again
    again = run([*args, "resume=true"])
    assert "already trained" in again.stdout + again.stderr


@pytest.mark.parametrize("launcher", ["basic", "joblib", "local"])  # local: submitit's processes
def test_multirun_sweep_gives_one_run_dir_per_seed(tmp_path, launcher):
    run(
        [
            "-m",
            *TINY,
            "stage=H",
            "algo.stages.H.updates=10",
            "seed=0,1",
            f"hydra/launcher={launcher}",
            f"hydra.sweep.dir={tmp_path}",
        ]
    )
    metrics = sorted(tmp_path.glob("*/metrics.json"))
    assert len(metrics) == 2
    assert all(json.loads(m.read_text())["updates_H"] == 10 for m in metrics)


def test_optuna_search_maximises_the_score_that_runs_return(tmp_path):
    run(
        [
            "-m",
            *TINY,
            "stage=H",
            "algo.stages.H.updates=20",
            "hydra/sweeper=ras_optuna",
            "hydra.sweeper.n_trials=2",
            f"hydra.sweep.dir={tmp_path}",
        ]
    )
    jobs = sorted(tmp_path.glob("[01]_*"))  # <job number>_<the overrides the sweeper chose>
    assert len(jobs) == 2 and all("algo.optim.critic_lr=" in j.name for j in jobs)
    scores = [json.loads((j / "metrics.json").read_text())["score_H"] for j in jobs]
    trials = [(j / ".hydra" / "overrides.yaml").read_text() for j in jobs]
    assert all("algo.optim.critic_lr=" in t for t in trials) and trials[0] != trials[1]
    from omegaconf import OmegaConf

    result = OmegaConf.load(tmp_path / "optimization_results.yaml")
    assert result.best_value == pytest.approx(max(scores))


def test_a_run_returns_its_stage_score_to_sweepers():
    from ras_torchrl.pipeline import objective

    metrics = {"score_H": 0.5, "score_V": 0.25, "score_RA": 0.125, "ras_accuracy": 0.9}
    assert [objective(s, metrics) for s in ("H", "V", "RA", "all", "eval", "export")] == [
        0.5,
        0.25,
        0.125,
        0.25,  # stage=all: the RAS set's
        0.9,
        None,
    ]
    assert objective("V", {}) is None  # a stage that did not train returns nothing, not 0


def test_csv_logger_records_the_config_as_hyperparameters(tmp_path):
    from omegaconf import OmegaConf

    from ras_torchrl.logger import make_logger

    cfg = compose(["env=harvester", "algo.stages.V.gamma=0.97"])
    logger = make_logger(cfg.logger, tmp_path, "run", OmegaConf.to_container(cfg, resolve=True))
    logger.log_scalar("H/loss_value", 1.0, step=1)
    hparams = (tmp_path / "logs" / "run" / "texts" / "hparams0.txt").read_text().splitlines()
    assert "algo.stages.V.gamma: 0.97" in hparams and "env.name: harvester" in hparams
    assert (tmp_path / "logs" / "run" / "scalars" / "H" / "loss_value.csv").is_file()


def test_wandb_logger_runs_offline(tmp_path):
    env = {k: v for k, v in os.environ.items() if not k.startswith("WANDB")}
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "ras_torchrl",
            *TINY,
            "stage=H",
            "algo.stages.H.updates=10",
            "logger=wandb",
            f"hydra.run.dir={tmp_path}",
        ],
        cwd=ROOT,
        env={**env, "WANDB_DIR": str(tmp_path), "OMP_NUM_THREADS": "1"},
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert list((tmp_path / "wandb").glob("offline-run-*")), "wandb should have written an offline run"


def compose(overrides):
    """The config ``python -m ras_torchrl <overrides>`` would run, without starting a process."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir

    import ras_torchrl.config  # noqa: F401  (registers the schema the yaml files name)

    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        return hydra_compose("config", overrides=overrides)


@pytest.mark.parametrize(
    "override, message",
    [
        ("+env.overrides.gravity=1", "valid constants"),
        ("algo.critic=mlp", "unknown critic 'mlp'"),
        ("device=cuda", "CUDA is not available"),
        ("device=gpu", "device must be cpu, cuda or cuda:<index>, got 'gpu'"),
        ("algo.stages.H.updates=-5", "algo.stages.H.updates must be >= 1, got -5"),
        ("algo.stages.V.target_fraction=2", "algo.stages.V.target_fraction must be in [0, 1], got 2"),
        ("algo.stages.V.uniform_fraction=1", "algo.stages.V.uniform_fraction must be 0 or in (0, 1)"),
        ("algo.stages.V.uniform_fraction=0.0001", "one fresh and one replayed state in batches of 1024"),
        ("algo.stages.V.uniform_pool=0", "algo.stages.V.uniform_pool must be >= 1, got 0"),
        ("algo.gamma=1.5", "gamma must be in (0, 1)"),
        ("algo.stages.V.gamma=1.0", "algo.stages.V.gamma must be in (0, 1)"),
        ("algo.stages.H.tau=0", "algo.stages.H.tau must be in (0, 1]"),
        ("algo.stages.V.retry_gammas=[0.9,1]", "algo.stages.V.retry_gammas must each be in (0, 1)"),
        ("algo.stages.V.target_steps=0", "algo.stages.V.target_steps must be >= 1, got 0"),
        ("algo.network.activation=gelu", "unknown activation 'gelu'"),
        ("logger=wandb logger.mode=sometimes", "logger.mode must be one of"),
        ("eval.adversaries=[bang_bang,hurricane]", "unknown eval.adversaries ['hurricane']"),
        ("eval.best_response.updates=0", "eval.best_response.updates must be >= 1"),
        ("eval.gradient.iterations=0", "eval.gradient.iterations must be >= 1"),
        ("eval.gradient.restarts=0", "eval.gradient.restarts must be >= 1"),
        ("eval.gradient.patience=0", "eval.gradient.patience must be >= 1"),
        ("eval.gradient.lr=0", "eval.gradient.lr must be > 0"),
        ("algo.network.ensemble=0", "algo.network.ensemble must be >= 1"),
        ("algo.critic_loss.loss_function=huber", "unknown algo.critic_loss.loss_function 'huber'"),
        ("algo.reach_scale=0", "algo.reach_scale must be > 0"),
        ("algo.stages.V.value_floor=0", "algo.stages.V.value_floor must be > 0 or null, got 0"),
        ("algo.network.asinh_scale=-1", "algo.network.asinh_scale must be >= 0"),
        ("algo.stages.V.network.asinh_scale=-1", "algo.stages.V.network.asinh_scale must be >= 0"),
        ("algo.stages.V.network.corners=-4", "algo.stages.V.network.corners must be >= 0"),
        ("algo.stages.RA.disturbance_corners=-1", "algo.stages.RA.disturbance_corners must be >= 0"),
        ("export.formats=[onnx,tflite]", "export.formats: unknown or empty"),
        ("export.check_states=1", "export.check_states must be >= 2"),
        ("+algo.stages.RA.network.width=3", "algo.stages.RA.network: unknown keys ['width']"),
        ("+algo.stages.V.network.critic=q", "algo.stages.V.network: unknown keys ['critic']"),
        ("+algo.gama=0.9", "algo: unknown keys ['gama']"),
    ],
)
def test_bad_configs_fail_with_clear_messages(override, message):
    if override == "device=cuda" and torch.cuda.is_available():
        pytest.skip("CUDA is available here")
    from omegaconf import OmegaConf

    from ras_torchrl.config import validate

    cfg = compose(override.split())
    with pytest.raises(ValueError, match=re.escape(message)):
        validate(cfg)
        get_problem(cfg.env.name, **OmegaConf.to_container(cfg.env.overrides))


@pytest.mark.parametrize(
    "override, message",
    [
        ("seed=abc", "Value 'abc' of type 'str' could not be converted to Integer\n    full_key: seed"),
        ("algo.stages.V.batch_size=1.5", "to Integer\n    full_key: algo.stages.V.batch_size"),
        ("algo.reach_margin_form=maybe", "full_key: algo.reach_margin_form"),
        ("eval.adversaries=gradient", "full_key: eval.adversaries"),
        ("algo.train.stop.patience=true", "full_key: algo.train.stop.patience"),
    ],
)
def test_values_of_the_wrong_type_are_refused_by_name(override, message):
    """The schema (ras_torchrl/config.py) refuses a value of the wrong type while Hydra composes."""
    from hydra.errors import ConfigCompositionException

    with pytest.raises(ConfigCompositionException) as info:
        compose([override])
    assert message in str(info.value.__cause__ or info.value), str(info.value.__cause__)


@pytest.mark.parametrize(
    "key",
    [
        "algo.critic_loss.td_weighted=true",
        "algo.target_smoothing.noise=0.2",
        "algo.weight_average=0.999",
        "algo.target_steps=4",
        "algo.stages.V.gamma_start=0.9",
        "algo.gamma_anneal_fraction=0.5",
        "algo.optim.lr_end_factor=0.1",
        "algo.replay_buffer.prioritized=true",
    ],
)
def test_removed_options_are_refused(key):
    """Options measured and removed (issue #23): setting one is an error, not silently ignored."""
    from hydra.errors import ConfigCompositionException

    name = key.split("=")[0]
    with pytest.raises(ConfigCompositionException, match=re.escape(f"Could not override '{name}'")):
        compose([key])


def test_stage_eval_checks_its_inputs_before_any_work(tmp_path):
    """A run directory without V, or a budget below 1 set after the config was validated, fail at
    the start of ``stage=eval``: nothing is written."""
    from ras_torchrl.checkpoint import CheckpointError
    from ras_torchrl.pipeline import Pipeline

    cfg = compose(["stage=eval", "logger=csv"])
    problem = get_problem("double_integrator")
    for stage in ("H", "V"):  # headers only: what the checks read
        save_checkpoint(
            stage_checkpoint_path(tmp_path, stage, "best"), {"stage": stage, "problem": problem.describe()}
        )
    (tmp_path / "checkpoints" / "V_best.pt").rename(tmp_path / "V_best.pt")  # H found, V missing
    with pytest.raises(CheckpointError, match="stage eval needs a trained stage V"):
        Pipeline(cfg, problem, tmp_path)
    with pytest.raises(CheckpointError, match=re.escape("with u_max=3.0 (configured: 2.0)")):
        Pipeline(cfg, get_problem("double_integrator", u_max=2.0), tmp_path)
    (tmp_path / "V_best.pt").rename(tmp_path / "checkpoints" / "V_best.pt")
    cfg.ra_checkpoint = str(tmp_path / "nope")  # asked for by name: an error, not a skipped baseline
    with pytest.raises(CheckpointError, match="needs a trained stage RA"):
        Pipeline(cfg, get_problem("double_integrator"), tmp_path)
    cfg.ra_checkpoint = None
    pipeline = Pipeline(cfg, get_problem("double_integrator"), tmp_path)
    (tmp_path / "checkpoints" / "V_best.pt").unlink()
    cfg.eval.best_response.updates = 0
    with pytest.raises(ValueError, match=re.escape("eval.best_response.updates must be >= 1")):
        pipeline.evaluate()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["checkpoints"]  # no logs, metrics or report
    with pytest.raises(CheckpointError, match="stage export needs a trained stage V"):
        pipeline.export()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["checkpoints"]


@pytest.mark.parametrize(
    "overrides, message",
    [
        (["stage=X"], "unknown stage 'X'"),
        (["threads=-1"], "threads must be a positive integer or null"),
        (["experiment=vtol_fast", "env=harvester"], "experiment=vtol_fast is a preset for env=vtol"),
        (["env=vtol", "stage=certify", "certify.method=grid"], "vtol has 18 state dimensions, more than"),
        (["certify.method=cells"], "certify.method must be one of ('auto', 'grid', 'tubes')"),
    ],
)
def test_bad_config_on_the_command_line_exits_with_the_message(tmp_path, overrides, message):
    proc = run([*TINY, *overrides, f"hydra.run.dir={tmp_path}"], check=False)
    assert proc.returncode != 0 and message in proc.stderr, proc.stderr[-2000:]
    assert not (tmp_path / "config.yaml").exists()  # a rejected run leaves no config behind


def test_a_run_directory_is_never_trained_over(tmp_path):
    """Without ``resume=true`` a stage's checkpoints are not overwritten, nor with it for other
    problem constants or networks; every refusal leaves the run as it was."""
    args = [*TINY, "stage=H", "algo.stages.H.updates=20", f"hydra.run.dir={tmp_path}"]
    run(args)
    best = (tmp_path / "checkpoints" / "H_best.pt").read_bytes()
    config = (tmp_path / "config.yaml").read_text()
    proc = run([*args, "algo.stages.H.updates=30"], check=False)
    assert proc.returncode != 0 and "already holds stage H checkpoints" in proc.stderr, proc.stderr[-2000:]
    assert (tmp_path / "checkpoints" / "H_best.pt").read_bytes() == best
    assert (tmp_path / "config.yaml").read_text() == config
    proc = run([*args, "resume=true", "+env.overrides.d_max=1.0"], check=False)  # other constants
    assert proc.returncode != 0 and "with d_max=2.0 (configured: 1.0)" in proc.stderr, proc.stderr[-2000:]
    assert (tmp_path / "config.yaml").read_text() == config
    proc = run([*args, "resume=true", "algo.network.actor_hidden=[8]"], check=False)  # other networks
    assert proc.returncode != 0 and "cannot resume stage H: checkpoint networks" in proc.stderr
    assert (tmp_path / "config.yaml").read_text() == config
    (tmp_path / "checkpoints" / "H_last.pt").unlink()  # only the best: nothing to continue
    proc = run([*args, "resume=true"], check=False)
    assert proc.returncode != 0 and "holds H_best.pt but no H_last.pt" in proc.stderr
    assert (tmp_path / "checkpoints" / "H_best.pt").read_bytes() == best
    proc = run(
        [*TINY, "stage=V", "resume=true", f"hydra.run.dir={tmp_path}"]
    )  # H is not trained: its best serves
    assert (tmp_path / "checkpoints" / "V_best.pt").is_file()
    assert "grid solution loaded from" in proc.stdout + proc.stderr  # stage H solved it once
    # nothing to continue (a mistyped path, or a sweep's job that never started): said, then a new run
    proc = run([*TINY, "stage=H", "resume=true", f"hydra.run.dir={tmp_path / 'new'}"])
    assert "holds no checkpoints: this is a new run" in proc.stdout + proc.stderr
    assert (tmp_path / "new" / "checkpoints" / "H_best.pt").is_file()


def test_the_training_score_rolls_out_over_the_evaluations_horizon(tmp_path):
    """``eval.train_steps: null`` (the default) scores a stage on rollouts of ``eval.steps``, the
    horizon Claims 2 and 3 judge: a reach the evaluation counts is no failure while training. The
    paper problems' tuned files keep the 200 steps their figures were measured with."""
    from examples.dubins_wind import DubinsWind  # an instance: no registration left behind
    from ras_torchrl.pipeline import Pipeline

    base = ["stage=H", "eval.grid_reference=false", "eval.steps=321"]
    cfg = compose([*base, "env=custom", "env.problem=examples.dubins_wind:DubinsWind"])
    assert cfg.eval.train_steps is None
    pipeline = Pipeline(cfg, DubinsWind(), tmp_path / "custom")
    assert pipeline.set_evaluator("H").steps == 321
    cfg = compose([*base, "env=harvester"])
    assert Pipeline(cfg, get_problem("harvester"), tmp_path / "harvester").set_evaluator("H").steps == 200
    cfg = compose([*base, "env=harvester", "eval.train_steps=null"])
    assert Pipeline(cfg, get_problem("harvester"), tmp_path / "h2").set_evaluator("H").steps == 321
