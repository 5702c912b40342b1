"""A regular (non-editable) wheel install runs from outside the checkout, configs included."""

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SKIP = (".git", ".venv", "build", "*.egg-info", "outputs", "multirun", "wandb", "__pycache__", ".*_cache")


def sh(*args, **kw) -> str:
    proc = subprocess.run(args, capture_output=True, text=True, timeout=300, **kw)
    assert proc.returncode == 0, (
        f"{args}: exit {proc.returncode}\n{proc.stdout[-2000:]}\n{proc.stderr[-3000:]}"
    )
    return proc.stdout


def test_wheel_installs_and_runs_from_another_folder(tmp_path):
    src, dist, venv, work = (tmp_path / d for d in ("src", "dist", "venv", "elsewhere"))
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(*SKIP))  # no stale build/ in the wheel
    pip = [sys.executable, "-m", "pip"]
    sh(*pip, "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(dist), str(src))
    (wheel,) = dist.glob("*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    code = {p.relative_to(src).as_posix() for d in ("envs", "ras_torchrl") for p in (src / d).rglob("*.py")}
    configs = {"ras_torchrl/" + p.relative_to(src).as_posix() for p in (src / "conf").rglob("*.yaml")}
    missing = (code | configs) - names
    assert not missing, sorted(missing)

    # a fresh venv holding only the wheel; the dependencies come from this env, after the wheel
    sh(sys.executable, "-m", "venv", "--without-pip", str(venv))
    python = str(venv / "bin" / "python")
    sh(*pip, "--python", python, "install", "-q", "--no-deps", "--no-index", str(wheel))
    site = Path(sh(python, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))").strip())
    deps = {sysconfig.get_path("purelib"), sysconfig.get_path("platlib")}
    (site / "deps.pth").write_text("\n".join(sorted(deps)) + "\n")

    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env.update(WANDB_MODE="disabled", MPLBACKEND="Agg", OMP_NUM_THREADS="1")
    show = "import envs, ras_torchrl; print(envs.__file__, ras_torchrl.__file__)"
    where = sh(python, "-c", show, cwd=work, env=env)
    assert all(Path(f).is_relative_to(site) for f in where.split()), where
    overrides = ["algo=tabular", "algo.resolution=41", "progress_bar=false", "algo.clbf=false", "threads=1"]
    sh(str(venv / "bin" / "ras-torchrl"), *overrides, "hydra.run.dir=out", cwd=work, env=env)
    metrics = json.loads((work / "out" / "metrics.json").read_text())
    assert all(metrics["converged"].values()) and metrics["resolution"] == [41, 41]
