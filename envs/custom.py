"""User-defined problems: check a :class:`Problem` subclass, register it, load it by ``module:Class``.

>>> import dataclasses, envs
>>> @envs.register_problem
... @dataclasses.dataclass(frozen=True)
... class MyProblem(envs.Problem):
...     ...  # constants, boxes, _step, target_margin, safety_margin (README, "Your own problem")

``validate_problem`` runs every method on a small sample and raises :class:`ProblemError` naming
the class and the method at fault, so a broken problem fails before any training.
"""

from __future__ import annotations

import dataclasses
import importlib
import importlib.util
import math
import os
import re
import sys

import torch

from .problem import TWO_PI, Problem
from .registry import PROBLEMS

#: class variables every problem sets
CLASS_VARIABLES = ("name", "state_names", "control_names", "disturbance_names")
#: the methods a subclass must implement (the base class raises ``NotImplementedError``)
METHODS = ("_step", "target_margin", "safety_margin")
BOUNDS = ("control_bounds", "disturbance_bounds", "sample_bounds")
#: states (and actions) of the sample on which ``validate_problem`` runs the methods
SAMPLE_SIZE = 64
_NAME = re.compile(r"^[A-Za-z0-9_.-]+$")


class ProblemError(ValueError):
    """A user-defined problem that breaks the contract of :class:`envs.Problem`."""


def _cls_name(obj) -> str:
    cls = obj if isinstance(obj, type) else type(obj)
    return cls.__name__


# ----------------------------------------------------------------- class checks
def validate_problem_class(cls) -> None:
    """The checks that need no instance: a frozen-dataclass subclass of ``Problem`` with the class
    variables, the methods and a constant for every annotated field."""
    if not isinstance(cls, type) or not issubclass(cls, Problem):
        raise ProblemError(f"{cls!r} is not a subclass of envs.Problem")
    c = cls.__name__
    fields = {f.name for f in dataclasses.fields(cls)}
    own = [
        k
        for k, v in cls.__dict__.get("__annotations__", {}).items()
        if k not in fields and "ClassVar" not in str(v) and k not in (*CLASS_VARIABLES, "angle_dims")
    ]
    if own:
        raise ProblemError(
            f"{c} declares constants {own} that are not dataclass fields: decorate it with "
            "@dataclasses.dataclass(frozen=True)"
        )
    for var in CLASS_VARIABLES:
        if not hasattr(cls, var):
            raise ProblemError(f"{c} must set the class variable {var}")
    if not isinstance(cls.name, str) or not _NAME.match(cls.name):
        raise ProblemError(f"{c}.name must be a non-empty string of letters, digits, '_', '.', '-'")
    for var in CLASS_VARIABLES[1:]:
        value = getattr(cls, var)
        if (
            not isinstance(value, tuple | list)
            or not value
            or not all(isinstance(v, str) and v for v in value)
        ):
            raise ProblemError(f"{c}.{var} must be a non-empty tuple of names, got {value!r}")
        if len(set(value)) != len(value):
            raise ProblemError(f"{c}.{var} has repeated names: {value!r}")
    n = len(cls.state_names)
    angles = cls.angle_dims
    if (
        not isinstance(angles, tuple | list)
        or not all(isinstance(i, int) and not isinstance(i, bool) and 0 <= i < n for i in angles)
        or len(set(angles)) != len(angles)
    ):
        raise ProblemError(f"{c}.angle_dims must be distinct state indices in [0, {n}), got {angles!r}")
    for method in METHODS:
        if getattr(cls, method) is getattr(Problem, method):
            raise ProblemError(f"{c} must implement {method}")
    for prop in BOUNDS:
        if getattr(cls, prop) is getattr(Problem, prop):
            raise ProblemError(f"{c} must implement the property {prop}")


# ----------------------------------------------------------------- instance checks
def _bounds(problem: Problem, prop: str, size: int, strict: bool) -> tuple[tuple[float, ...], ...]:
    c = _cls_name(problem)
    try:
        value = getattr(problem, prop)
    except NotImplementedError:
        raise ProblemError(f"{c} must implement the property {prop}") from None
    except Exception as exc:
        raise ProblemError(f"{c}.{prop} raised {type(exc).__name__}: {exc}") from exc
    try:
        low, high = value
        low, high = tuple(float(v) for v in low), tuple(float(v) for v in high)
    except (TypeError, ValueError):
        raise ProblemError(
            f"{c}.{prop} must be a pair (low, high) of tuples of numbers, got {value!r}"
        ) from None
    if len(low) != size or len(high) != size:
        raise ProblemError(
            f"{c}.{prop} needs {size} numbers in low and in high, got {len(low)} and {len(high)}"
        )
    for i, (lo, hi) in enumerate(zip(low, high)):
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise ProblemError(f"{c}.{prop}: dimension {i} is not finite ({lo}, {hi})")
        if not (lo < hi if strict else lo <= hi):
            raise ProblemError(f"{c}.{prop}: dimension {i} needs low < high, got ({lo}, {hi})")
    return low, high


def _call(problem: Problem, method: str, *args) -> torch.Tensor:
    c = _cls_name(problem)
    try:
        out = getattr(problem, method)(*args)
    except NotImplementedError:
        raise ProblemError(f"{c} must implement {'_step' if method == 'step' else method}") from None
    except ProblemError:
        raise
    except Exception as exc:
        raise ProblemError(f"{c}.{method} raised {type(exc).__name__}: {exc}") from exc
    if not isinstance(out, torch.Tensor):
        raise ProblemError(f"{c}.{method} returned {type(out).__name__}, expected a torch.Tensor")
    return out


def _check_output(problem: Problem, method: str, out: torch.Tensor, shape, dtype, what: str) -> None:
    c = _cls_name(problem)
    if tuple(out.shape) != tuple(shape):
        raise ProblemError(
            f"{c}.{method} returned shape {tuple(out.shape)}, expected {tuple(shape)} ({what})"
        )
    if out.dtype != dtype:
        raise ProblemError(f"{c}.{method} returned dtype {out.dtype} for {dtype} states, expected {dtype}")
    bad = ~torch.isfinite(out)
    if bad.any():
        idx = [tuple(i) for i in bad.nonzero().tolist()[:3]]
        raise ProblemError(
            f"{c}.{method} returned {int(bad.sum())} non-finite value(s) ({what}), e.g. at index {idx}"
        )


def validate_problem(problem: Problem, sample_size: int = SAMPLE_SIZE, seed: int = 0) -> Problem:
    """Check ``problem`` against the contract of :class:`envs.Problem`; return it unchanged.

    The class variables and boxes, then on ``sample_size`` states of the sampling box (float32
    and float64), random actions in the boxes, and the successors: ``step`` returns ``(B, n)``
    in the states' dtype, ``target_margin`` and ``safety_margin`` return ``(B,)``, all finite;
    the same for a ``(2, B/2)`` batch and a single state. Raises :class:`ProblemError` naming the
    class and the method.
    """
    validate_problem_class(type(problem))
    c = _cls_name(problem)
    if not (isinstance(problem.dt, int | float) and math.isfinite(problem.dt) and problem.dt > 0):
        raise ProblemError(f"{c}.dt must be a positive number, got {problem.dt!r}")
    n, m_u, m_d = problem.state_dim, problem.control_dim, problem.disturbance_dim
    _bounds(problem, "control_bounds", m_u, strict=True)
    _bounds(problem, "disturbance_bounds", m_d, strict=True)
    low, high = _bounds(problem, "sample_bounds", n, strict=True)
    for i in problem.angle_dims:
        if abs((high[i] - low[i]) - TWO_PI) > 1e-5:
            raise ProblemError(
                f"{c}.sample_bounds: angle dimension {i} ({problem.state_names[i]}) must span one period "
                f"2*pi (e.g. -pi to pi), got ({low[i]}, {high[i]})"
            )
    try:
        problem.describe()
    except Exception as exc:
        raise ProblemError(f"{c}.describe raised {type(exc).__name__}: {exc}") from exc
    gen = torch.Generator().manual_seed(seed)
    b = int(sample_size)
    for dtype in (torch.float32, torch.float64):
        try:
            x = problem.sample(b, generator=gen, dtype=dtype)
        except Exception as exc:
            raise ProblemError(f"{c}.sample raised {type(exc).__name__}: {exc}") from exc
        actions = []
        for which, size in (("control", m_u), ("disturbance", m_d)):
            lo, hi = problem._box(which, dtype)
            actions.append(lo + torch.rand(b, size, generator=gen, dtype=dtype) * (hi - lo))
        u, d = actions
        nxt = _call(problem, "step", x, u, d)
        _check_output(problem, "_step", nxt, (b, n), dtype, f"step of {b} states, {dtype}")
        for states, what in ((x, "sampled states"), (nxt, "successor states")):
            for method in ("target_margin", "safety_margin"):
                out = _call(problem, method, states)
                _check_output(problem, method, out, (b,), dtype, f"{b} {what}, {dtype}")
        # other batch shapes: (2, B/2) and a single state
        half = b // 2
        shaped = [(x[: 2 * half].reshape(2, half, n), u[: 2 * half].reshape(2, half, m_u), (2, half))]
        shaped.append((x[0], u[0], ()))
        for xs, us, batch in shaped:
            ds = d[: 2 * half].reshape(2, half, m_d) if batch else d[0]
            out = _call(problem, "step", xs, us, ds)
            _check_output(problem, "_step", out, (*batch, n), dtype, f"states of shape {tuple(xs.shape)}")
            for method in ("target_margin", "safety_margin"):
                out = _call(problem, method, xs)
                _check_output(problem, method, out, batch, dtype, f"states of shape {tuple(xs.shape)}")
    return problem


# ----------------------------------------------------------------- registry
def register_problem(cls: type[Problem] | None = None, *, replace: bool = False):
    """Add a problem class to ``envs.PROBLEMS`` under ``cls.name``, after :func:`validate_problem`
    on an instance with the default constants; returns ``cls`` (usable as a class decorator, also
    as ``@register_problem(replace=True)``).

    Registering another class under a taken name is a :class:`ProblemError` unless ``replace``;
    the same class again, or a re-definition of it (same module and qualified name, e.g. after a
    reload), is accepted.
    """
    if cls is None:
        return lambda c: register_problem(c, replace=replace)
    validate_problem_class(cls)
    try:
        instance = cls()
    except Exception as exc:
        raise ProblemError(
            f"{cls.__name__}() raised {type(exc).__name__}: {exc}; every constant needs a default"
        ) from exc
    validate_problem(instance)
    old = PROBLEMS.get(cls.name)
    if old is not None and old is not cls and not replace:
        same = (old.__module__, old.__qualname__) == (cls.__module__, cls.__qualname__)
        if not same:
            raise ProblemError(
                f"problem name {cls.name!r} of {cls.__module__}.{cls.__qualname__} is already registered "
                f"to {old.__module__}.{old.__qualname__}; give {cls.__name__} its own name, or pass "
                "replace=True"
            )
    PROBLEMS[cls.name] = cls
    return cls


def _is_module(name: str) -> bool:
    try:
        return importlib.util.find_spec(name) is not None
    except (ImportError, ValueError):  # "module.Class" whose module is no package, or a broken import
        return False


def _problem_classes(module) -> list[str]:
    return sorted(
        k
        for k, v in vars(module).items()
        if isinstance(v, type) and issubclass(v, Problem) and v is not Problem
    )


def load_problem_class(spec: str) -> type[Problem]:
    """The class of ``spec`` = ``"module:Class"`` (or ``"module.Class"``), the module imported from
    the current directory or ``PYTHONPATH``."""
    if not isinstance(spec, str) or not spec.strip():
        raise ProblemError(
            "env.problem must name a problem class as <module>:<Class> "
            f"(e.g. env.problem=examples.dubins_wind:DubinsWind), got {spec!r}"
        )
    spec = spec.strip()
    module_name, sep, class_name = spec.partition(":")
    if not sep:
        module_name, _, class_name = spec.rpartition(".")
    if not module_name or not class_name:
        raise ProblemError(f"env.problem must be <module>:<Class>, got {spec!r}")
    cwd = os.getcwd()
    if cwd not in sys.path and "" not in sys.path:
        sys.path.insert(0, cwd)
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        parts = module_name.split(".")
        if exc.name in {".".join(parts[: i + 1]) for i in range(len(parts))}:
            raise ProblemError(
                f"env.problem={spec}: no module {module_name!r} ({exc}); it is imported from the current "
                f"directory ({cwd}) or PYTHONPATH"
            ) from exc
        raise ProblemError(f"env.problem={spec}: importing {module_name!r} failed: {exc}") from exc
    except Exception as exc:
        raise ProblemError(
            f"env.problem={spec}: importing {module_name!r} raised {type(exc).__name__}: {exc}"
        ) from exc
    cls = getattr(module, class_name, None)
    if cls is None and not sep and _is_module(spec):
        cls = importlib.import_module(spec)  # "package.module" without its class: said below
    if cls is None:
        raise ProblemError(
            f"env.problem={spec}: module {module_name!r} ({getattr(module, '__file__', '?')}) has no "
            f"{class_name!r}; problem classes in it: {', '.join(_problem_classes(module)) or 'none'}"
        )
    if isinstance(cls, type(sys)):
        raise ProblemError(
            f"env.problem={spec} names a module; add the class: env.problem={cls.__name__}:<Class> "
            f"(problem classes in it: {', '.join(_problem_classes(cls)) or 'none'})"
        )
    if not isinstance(cls, type) or not issubclass(cls, Problem):
        raise ProblemError(f"env.problem={spec}: {class_name} is not a subclass of envs.Problem")
    return cls


def problem_from_config(name: str, problem: str | None = None, overrides: dict | None = None) -> Problem:
    """The problem of an ``env`` config: ``problem`` (``module:Class``, loaded and registered) or the
    registered ``name``, with the constants ``overrides``, checked by :func:`validate_problem`."""
    from .registry import get_problem

    if problem:
        name = register_problem(load_problem_class(problem)).name
    elif name == "custom":
        raise ProblemError(
            "env=custom needs the problem class: env.problem=<module>:<Class> "
            "(e.g. env.problem=examples.dubins_wind:DubinsWind), importable from the current directory "
            "or PYTHONPATH"
        )
    return validate_problem(get_problem(name, **(overrides or {})))
