"""Checkpoints: plain state dicts and data (loadable with ``torch.load(weights_only=True)``),
written atomically (temporary file + ``os.replace``), with clear errors on load.

A stage's checkpoints are ``run_dir/checkpoints/<stage>_{last,best}.pt``, each a
:class:`StageCheckpoint`; with ``train.exact_resume`` its replay buffer goes with the last one
(``<stage>_buffer/``, :func:`save_buffer`).
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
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


def plain_data(value):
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
        trained, configured = plain_data(ckpt["problem"]), plain_data(problem.describe())
        # constants a newer problem class added are not in older checkpoints: compare the shared ones
        differ = sorted(k for k in trained.keys() & configured.keys() if trained[k] != configured[k])
        if differ:
            pairs = ", ".join(f"{k}={trained[k]} (configured: {configured[k]})" for k in differ)
            raise CheckpointError(
                f"{path} was trained on {found} with {pairs}; set env.overrides to match, "
                "or train this stage for the configured problem"
            )
    return ckpt


@dataclasses.dataclass
class StageCheckpoint:
    """One stage's checkpoint: what stage V, the evaluation and the export read (the networks,
    their config, the kernel threshold), and what a resume continues from.

    The file (:meth:`to_payload`) keeps the layout other modules index (``["networks"]``,
    ``["counters"]["updates"]``, ``["rng"]["torch"]``, ...): files of every version load.
    """

    stage: str
    problem: dict  #: ``Problem.describe()``: the problem's name and constants
    network_config: dict  #: ``StageNetworks.config``
    networks: dict  #: ``StageNetworks.state_dict()``
    loss: dict  #: the loss's online and target networks
    optimizers: dict  #: an Adam state dict per network
    hg_threshold: float  #: the kernel threshold of ``H_g`` the run used
    torch_rng: torch.Tensor  #: the global torch generator's state
    env_rng: torch.Tensor  #: the env's generator's state
    gamma: float | None = None  #: the stage's discount (``None``: a file from before it was kept)
    updates: int = 0
    frames: int = 0  #: env steps collected
    train_seconds: float = 0.0
    best_score: float = -float("inf")
    best_at: int = 0  #: the update the best checkpoint was saved at
    done: bool = False  #: the stage reached its budget
    metrics: dict = dataclasses.field(default_factory=dict)  #: of the latest evaluation
    best_metrics: dict = dataclasses.field(default_factory=dict)  #: of the best evaluation
    provenance: dict = dataclasses.field(default_factory=dict)  #: e.g. stage V's stage-H checkpoint
    #: ``train.exact_resume``: the collector's state dict (frames, iterations) and its envs'
    #: in-flight states (:meth:`ras_torchrl.data.ResumableEnv.in_flight`), else ``None``
    collector_state: dict | None = None
    in_flight: dict | None = None
    batch_updates: int = 0  #: updates done on the collector's latest batch
    #: :class:`~ras_torchrl.callbacks.Convergence`: why the stage ended (``"patience"``, ``"budget"``,
    #: ``"time"``; ``None`` while it runs), whether it had converged, and its last improvement
    #: (update, score, and with a grid the set's IoU with the grid's)
    stop_reason: str | None = None
    converged: bool | None = None
    improved_at: int = 0
    reference_score: float = -float("inf")
    reference_iou: float = -float("inf")
    #: ``algo.stages.<S>.retry_gammas``: how many the stage has gone on at, and the update the
    #: latest began (``gamma`` is the one it trains at)
    retries: int = 0
    retry_start: int = 0
    #: ``algo.stages.<S>.failure_share``: the states of failed claims its batches draw from
    #: (``None``: none)
    failures: torch.Tensor | None = None

    _COUNTERS = ("updates", "frames", "train_seconds")

    def to_payload(self) -> dict:
        """The file's plain data."""
        flat = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        for key in (*self._COUNTERS, "torch_rng", "env_rng", "collector_state", "in_flight"):
            del flat[key]
        collector = None
        if self.collector_state is not None:
            collector = {"state": self.collector_state, "carrier": self.in_flight}
        return {
            **flat,
            "counters": {k: getattr(self, k) for k in self._COUNTERS},
            "rng": {"torch": self.torch_rng, "env": self.env_rng},
            "collector": collector,
        }

    @classmethod
    def from_payload(cls, payload: dict) -> StageCheckpoint:
        """The record of a loaded file; entries it does not know (options of older versions) are
        not read."""
        names = {f.name for f in dataclasses.fields(cls)}
        collector = payload.get("collector") or {}
        return cls(
            **{k: v for k, v in payload.items() if k in names},
            **{k: payload["counters"][k] for k in cls._COUNTERS},
            torch_rng=payload["rng"]["torch"],
            env_rng=payload["rng"]["env"],
            collector_state=collector.get("state"),
            in_flight=collector.get("carrier"),
        )

    def save(self, path: Path) -> None:
        save_checkpoint(path, self.to_payload())


def save_buffer(buffer, directory: Path, updates: int) -> None:
    """``buffer.dumps`` into a temporary directory, then swapped in for ``directory``: a crash leaves
    the previous one (its stamp, ``updates``, tells which checkpoint it belongs to)."""
    final = Path(directory)
    tmp, old = final.with_name(f".{final.name}.tmp"), final.with_name(f".{final.name}.old")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    buffer.dumps(tmp)
    write_json(tmp / "stamp.json", {"updates": updates})
    if final.exists():
        final.rename(old)
    tmp.rename(final)
    shutil.rmtree(old, ignore_errors=True)


def load_buffer(buffer, directory: Path, updates: int) -> bool:
    """``buffer.loads`` of the buffer :func:`save_buffer` saved with update ``updates``; ``False``
    (and nothing loaded) if there is none."""
    stamp = Path(directory) / "stamp.json"
    if not stamp.is_file() or json.loads(stamp.read_text())["updates"] != updates:
        return False
    buffer.loads(directory)
    return True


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
