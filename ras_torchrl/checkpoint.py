"""Checkpoints: plain state dicts and data (loadable with ``torch.load(weights_only=True)``),
written atomically (temporary file + ``os.replace``), with clear errors on load."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import torch

FORMAT_VERSION = 1


class CheckpointError(RuntimeError):
    """A checkpoint is missing, unreadable, or does not match what the caller needs."""


def _umask_mode() -> int:
    """The mode a plain ``open()`` would give a new file (``mkstemp`` uses 0600)."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def atomic_write(path: Path, write, mode: str = "wb") -> None:
    """Call ``write(file)`` on a temporary file next to ``path``, then move it onto ``path``:
    a crash leaves the previous file intact."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, mode) as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, _umask_mode())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def save_checkpoint(path: Path, payload: dict) -> None:
    """Write ``payload`` to ``path`` atomically."""
    atomic_write(path, lambda f: torch.save({"format_version": FORMAT_VERSION, **payload}, f))


def write_json(path: Path, data: dict) -> None:
    """Write ``data`` as JSON to ``path`` atomically."""
    atomic_write(path, lambda f: json.dump(data, f, indent=2, sort_keys=True), mode="w")


def _plain(value):
    """Tuples and tensors as lists, so constants compare alike before and after a ``torch.save``
    round trip."""
    return json.loads(json.dumps(value, default=lambda v: v.tolist() if hasattr(v, "tolist") else repr(v)))


def load_checkpoint(path: Path, problem=None, stage: str | None = None) -> dict:
    """Load a checkpoint, checking that it is for ``problem`` and ``stage`` when given.

    ``problem``: a problem name, or a :class:`envs.Problem`, whose constants (``env.overrides``)
    must then equal the ones the checkpoint was trained with.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint not found: {path}")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several types for corrupt files
        raise CheckpointError(f"cannot read checkpoint {path}: {exc}") from exc
    if not isinstance(ckpt, dict) or ckpt.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(f"{path} is not a ras_torchrl checkpoint (format {FORMAT_VERSION})")
    found = ckpt["problem"]["name"]
    name = problem if problem is None or isinstance(problem, str) else problem.name
    if name is not None and found != name:
        raise CheckpointError(f"{path} is a checkpoint of problem {found!r}, not {name!r}")
    if stage is not None and ckpt["stage"] != stage:
        raise CheckpointError(f"{path} is a stage-{ckpt['stage']} checkpoint, expected stage {stage}")
    if problem is not None and not isinstance(problem, str):
        trained, configured = _plain(ckpt["problem"]), _plain(problem.describe())
        # constants a newer problem class added are not in older checkpoints: compare the shared ones
        differ = sorted(k for k in trained.keys() & configured.keys() if trained[k] != configured[k])
        if differ:
            pairs = ", ".join(f"{k}={trained[k]} (configured: {configured[k]})" for k in differ)
            raise CheckpointError(
                f"{path} was trained on {found} with {pairs}; set env.overrides to match, "
                "or train this stage for the configured problem"
            )
    return ckpt


def stage_checkpoint_path(run_dir: Path, stage: str, which: str = "last") -> Path:
    return Path(run_dir) / "checkpoints" / f"{stage}_{which}.pt"


def run_dir_of(checkpoint: str | Path) -> Path | None:
    """The run directory of a checkpoint at :func:`stage_checkpoint_path`'s place (``None`` for a
    file elsewhere)."""
    p = Path(checkpoint)
    return p.parents[1] if p.parent.name == "checkpoints" else None


def resolve_stage_checkpoint(path_or_run_dir: str | Path, stage: str) -> Path:
    """A checkpoint file, or a run directory whose best (else last) stage checkpoint is used."""
    p = Path(path_or_run_dir).expanduser()
    if p.is_dir():
        for which in ("best", "last"):
            candidate = stage_checkpoint_path(p, stage, which)
            if candidate.is_file():
                return candidate
        raise CheckpointError(
            f"no stage-{stage} checkpoint in run directory {p} (looked in {p / 'checkpoints'})"
        )
    if not p.is_file():
        raise CheckpointError(f"stage-{stage} checkpoint not found: {p}")
    return p


def load_stage(problem, where, stage: str, device="cpu"):
    """``(networks, checkpoint)`` of a finished stage from a checkpoint file or a run directory
    (its best checkpoint); the checkpoint dict also records its ``path``."""
    from .networks import StageNetworks

    path = resolve_stage_checkpoint(where, stage)
    ckpt = load_checkpoint(path, problem, stage)
    return StageNetworks.from_checkpoint(problem, ckpt).to(device), {**ckpt, "path": str(path)}
