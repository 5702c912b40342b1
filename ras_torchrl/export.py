"""``stage=export``: the switching policy ``pi_RAS`` as files a controller can run without this package.

``<run_dir>/export/`` gets, for every format in ``export.formats`` (``onnx``: ``.onnx`` for ONNX
Runtime and other ONNX engines; ``torch_export``: ``.pt2``, a ``torch.export`` program):

- ``pi_ras``: ``state [B, n] -> action [B, m]``, the switch of eq. (switch) with both actors and
  the stage-H value it needs inside (``pi_H`` where ``H_g > 0``, ``pi_V`` elsewhere);
- ``values``: ``state -> (H, H_g, V)``, each ``[B]``, for monitoring (``H`` is the stage-H critic in
  margin form: its sign is the kernel's, the paper's ``H`` is ``min(H, 0)``);
- ``export.json``: the state, control and disturbance names in order, shapes, the action box, the
  ONNX opset, the package and torch versions, sources, and the parity of every file against the
  Python policy, measured when it was written on states from both sides of the switch.

The batch size ``B`` is dynamic. Everything is float32.
"""

from __future__ import annotations

import contextlib
import copy
import importlib.util
import logging
import warnings
from pathlib import Path

import numpy as np
import torch
from torch import nn

from . import __version__
from .checkpoint import atomic_write, write_json
from .data import sample_where
from .policy import SwitchingPolicy
from .targets import transform_hg

log = logging.getLogger(__name__)

FORMATS = {"onnx": ".onnx", "torch_export": ".pt2"}
#: what each exported graph returns, in order
OUTPUTS = {"pi_ras": ("action",), "values": ("H", "H_g", "V")}
INPUT = "state"
#: states (spread over the parity states) where the Python policy is run one at a time for the noise floor
NOISE_STATES = 1000


class ExportError(RuntimeError):
    """An export could not be written, or does not match the Python policy."""


class MonitoredValues(nn.Module):
    """``x -> (H(x), H_g(x), V(x))`` of a switching policy's stages (eq. Def_Hg for ``H_g``)."""

    def __init__(self, policy: SwitchingPolicy):
        super().__init__()
        self.policy = policy
        self.v_value = policy.v_nets.value()

    def forward(self, x: torch.Tensor):
        p = self.policy
        h = p.h_value(x).squeeze(-1)
        return h, transform_hg(h, p.problem.target_margin(x), p.hg_threshold), self.v_value(x).squeeze(-1)


def check_formats(formats) -> None:
    """Known format names, and the packages that write ONNX, before any work."""
    unknown = [f for f in formats if f not in FORMATS]
    if unknown or not formats:
        raise ValueError(f"export.formats: unknown or empty {list(formats)}; valid: {', '.join(FORMATS)}")
    if "onnx" in formats:
        missing = [m for m in ("onnx", "onnxscript") if importlib.util.find_spec(m) is None]
        if missing:
            raise ValueError(
                f"export.formats has onnx, which needs the packages {missing} "
                "(pip install onnx onnxscript), or use export.formats=[torch_export]"
            )


def parity_states(policy: SwitchingPolicy, n: int, seed: int) -> torch.Tensor:
    """``n`` states: half uniform over the sampling box (mostly ``pi_V``), half uniform inside T
    (where the kernel is, so ``pi_H`` too)."""
    problem = policy.problem
    gen = torch.Generator().manual_seed(seed)
    inside = sample_where(problem, lambda y: problem.target_margin(y) > 0, n // 2, gen, what="T")
    return torch.cat((inside, problem.sample(n - len(inside), generator=gen)))


def python_batch_noise(
    policy: SwitchingPolicy, x: torch.Tensor, batched: np.ndarray
) -> tuple[float, np.ndarray]:
    """The float32 noise floor: the largest difference between ``policy`` run one state at a time
    and its ``batched`` actions at ``x``, on :data:`NOISE_STATES` states spread evenly over ``x`` (so
    over both halves of :func:`parity_states`: pi_H's side inside T and pi_V's in the box); returns
    it and the states' indices."""
    idx = np.unique(np.linspace(0, len(x) - 1, min(len(x), NOISE_STATES)).astype(int))
    single = torch.cat([policy(x[i : i + 1]) for i in idx]).numpy()
    return float(np.abs(single - batched[idx]).max()), idx


def _export_program(module: nn.Module, example: torch.Tensor) -> torch.export.ExportedProgram:
    batch = torch.export.Dim("batch", min=1)
    # a copy: the ONNX translation below may leave the traced module's constants unusable
    module = copy.deepcopy(module).eval()
    return torch.export.export(module, (example,), dynamic_shapes={"x": {0: batch}})


@contextlib.contextmanager
def _quiet(names=("onnx_ir", "onnxscript", "torch.onnx")):
    """The ONNX translator logs every pass at INFO, a warning per missing torchvision op, and torch's
    own deprecation warnings when it copies the program."""
    loggers = [logging.getLogger(n) for n in names]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.ERROR)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)
            yield
    finally:
        for lg, level in zip(loggers, levels):
            lg.setLevel(level)


def _onnx_translations() -> dict:
    """ONNX for the ops the problems' margins use that torch's translator lacks (``hypot``)."""
    from onnxscript import opset18 as op

    def hypot(a, b):
        return op.Sqrt(op.Add(op.Mul(a, a), op.Mul(b, b)))

    return {torch.ops.aten.hypot.default: hypot, torch.ops.prims.hypot.default: hypot}


def _save_onnx(program: torch.export.ExportedProgram, example, outputs, path: Path) -> int:
    """Write the ONNX translation of ``program`` to ``path``; returns its ONNX opset."""
    try:
        with _quiet():
            onnx_program = torch.onnx.export(
                program,
                (example,),
                dynamo=True,
                input_names=[INPUT],
                output_names=list(outputs),
                custom_translation_table=_onnx_translations(),
                verbose=False,
            )
    except Exception as exc:  # the translator raises its own error types
        raise ExportError(
            f"{path.name}: torch's ONNX translator failed ({type(exc).__name__}: {str(exc)[:300]}). "
            "An op of the networks or of the problem's margins has no ONNX form; "
            "export.formats=[torch_export] still writes the .pt2 program"
        ) from exc
    proto = onnx_program.model_proto
    atomic_write(path, lambda f: f.write(proto.SerializeToString()))
    return next(o.version for o in proto.opset_import if o.domain in ("", "ai.onnx"))


def _arrays(out) -> list[np.ndarray]:
    """A graph's output (one tensor or a tuple) as a list of arrays."""
    return [t.numpy() for t in (out if isinstance(out, tuple) else (out,))]


def _run_files(path: Path, fmt: str, x: torch.Tensor) -> list[np.ndarray]:
    """The outputs of an exported file at ``x`` (ONNX through onnxruntime, when installed)."""
    if fmt == "torch_export":
        with torch.no_grad():
            return _arrays(torch.export.load(str(path)).module()(x))
    import onnxruntime

    options = onnxruntime.SessionOptions()
    options.intra_op_num_threads = 1
    session = onnxruntime.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
    return session.run(None, {INPUT: x.numpy()})


def export_policy(
    policy: SwitchingPolicy,
    out_dir: Path,
    formats=("onnx", "torch_export"),
    check_states: int = 10_000,
    tolerance: float = 1e-4,
    seed: int = 0,
    sources: dict | None = None,
) -> dict:
    """Write ``pi_ras`` and ``values`` in every format to ``out_dir`` (each file atomically), check
    each file against ``policy`` on :func:`parity_states`, write ``export.json`` and return it.

    Raises :class:`ExportError` (after writing ``export.json``) when a file differs from the
    Python policy by more than ``tolerance`` at any checked state. ``export.json`` also records the
    float32 noise floor, ``python_batch_noise``: how far the Python policy one state at a time is
    from itself on the whole batch (float32 sums in another order; see :func:`python_batch_noise`),
    and ``parity_on_noise_states``: each ``pi_ras`` file's difference on those same states."""
    check_formats(formats)
    policy = copy.deepcopy(policy).to("cpu").eval().requires_grad_(False)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    x = parity_states(policy, check_states, seed)
    modules = {"pi_ras": policy, "values": MonitoredValues(policy)}
    with torch.no_grad():
        reference = {name: _arrays(module(x)) for name, module in modules.items()}
        python_noise, noise_idx = python_batch_noise(policy, x, reference["pi_ras"][0])
    info = export_header(policy, x, reference["values"][1], tolerance, sources)
    info.update(python_batch_noise=python_noise, python_batch_noise_states=len(noise_idx))
    # each pi_ras file on the noise floor's own states (like for like with python_batch_noise)
    info["parity_on_noise_states"] = {}
    for name, module in modules.items():
        write_and_check(name, module, formats, x, reference[name], noise_idx, out_dir, info)
    for name in modules:  # files of an earlier export in other formats would not match this one
        for fmt in set(FORMATS) - set(formats):
            stale = out_dir / f"{name}{FORMATS[fmt]}"
            if stale.is_file():
                log.info("export: removing %s of an earlier export", stale.name)
                stale.unlink()
    write_json(out_dir / "export.json", info)
    worst = {k: max(v.values()) for k, v in info["parity"].items()}
    log.info(
        "export: %s in %s, largest |difference| to Python on %d states: %s; on %d of them, pi_ras %s "
        "and Python itself, one state at a time vs the batch: %.1e",
        list(info["files"]),
        out_dir,
        len(x),
        worst,
        len(noise_idx),
        info["parity_on_noise_states"],
        python_noise,
    )
    bad = {k: v for k, v in worst.items() if not v <= tolerance}
    if bad:
        raise ExportError(
            f"exported files differ from the Python policy by more than {tolerance}: {bad} "
            f"(details in {out_dir / 'export.json'})"
        )
    return info


def export_header(
    policy: SwitchingPolicy, x: torch.Tensor, hg: np.ndarray, tolerance: float, sources
) -> dict:
    """``export.json`` before the files: what the files compute, on which columns, and from what."""
    problem = policy.problem
    return {
        "problem": problem.name,
        "state_names": list(problem.state_names),  # the input's columns, in order
        "control_names": list(problem.control_names),  # pi_ras's output columns
        "disturbance_names": list(problem.disturbance_names),
        "input": {"name": INPUT, "shape": ["batch", problem.state_dim], "dtype": "float32"},
        "outputs": {name: list(outs) for name, outs in OUTPUTS.items()},
        "action_low": problem.control_low.tolist(),
        "action_high": problem.control_high.tolist(),
        "hg_threshold": policy.hg_threshold,
        "files": {},
        "parity": {},
        "parity_states": {"n": len(x), "pi_H_side": int((hg > 0).sum()), "pi_V_side": int((hg <= 0).sum())},
        "tolerance": tolerance,
        "torch": torch.__version__,
        "ras_torchrl": __version__,
        "sources": sources or {},
    }


def write_and_check(name, module, formats, x, reference, noise_idx, out_dir: Path, info: dict) -> None:
    """``module`` exported once, written in every format (``.pt2`` first: ONNX is translated from
    it), each file run on ``x`` against the Python ``reference``; ``info`` gets the files and the
    largest differences."""
    example = x[:16]
    program = _export_program(module, example)
    for fmt in sorted(formats, key=lambda f: f != "torch_export"):
        path = out_dir / f"{name}{FORMATS[fmt]}"
        if fmt == "torch_export":
            atomic_write(path, lambda f, p=program: torch.export.save(p, f))
        else:
            info["onnx_opset"] = _save_onnx(program, example, OUTPUTS[name], path)
        info["files"][f"{name}_{fmt}"] = path.name
        if fmt == "onnx" and importlib.util.find_spec("onnxruntime") is None:
            log.warning("onnxruntime is not installed: %s is not checked", path.name)
            continue
        got = _run_files(path, fmt, x)
        info["parity"][f"{name}_{fmt}"] = {
            out: float(np.abs(a - b).max()) for out, a, b in zip(OUTPUTS[name], got, reference)
        }
        if name == "pi_ras":
            on_noise = np.abs(got[0][noise_idx] - reference[0][noise_idx]).max()
            info["parity_on_noise_states"][f"{name}_{fmt}"] = float(on_noise)
