"""Name -> problem class registry and ``get_problem`` (user problems join it through
``envs.register_problem``, see ``envs/custom.py``)."""

from __future__ import annotations

import dataclasses
import math

from .double_integrator import DoubleIntegrator
from .harvester import Harvester
from .problem import Problem
from .vtol import VTOL

PROBLEMS: dict[str, type[Problem]] = {cls.name: cls for cls in (DoubleIntegrator, Harvester, VTOL)}


def problem_class(name: str) -> type[Problem]:
    """The problem class called ``name``; a ``ValueError`` lists the valid names."""
    try:
        return PROBLEMS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown problem {name!r}; valid names: {', '.join(sorted(PROBLEMS))}") from None


def get_problem(name: str, **overrides) -> Problem:
    """The problem ``name`` with the constants of PROBLEMS.md, any of them overridable.

    >>> get_problem("double_integrator", d_max=1.0).disturbance_high
    tensor([1.])
    """
    cls = problem_class(name)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(overrides) - set(fields))
    if unknown:
        raise ValueError(
            f"unknown constant(s) {unknown} for problem {name!r}; valid constants: {', '.join(fields)}"
        )
    clean = {}
    for key, value in overrides.items():
        default, kind = fields[key].default, fields[key].type
        if isinstance(default, bool) or kind in ("bool", bool):
            if not isinstance(value, bool):
                raise ValueError(f"{name}.{key} must be true or false, got {value!r}")
        elif isinstance(default, str) or kind in ("str", str):
            value = str(value)
        elif kind in ("int", int):
            if isinstance(value, bool) or int(value) != value:
                raise ValueError(f"{name}.{key} must be an integer, got {value!r}")
            value = int(value)
        elif isinstance(default, tuple):
            value = tuple(float(v) for v in value)
            if len(value) != len(default):
                raise ValueError(f"{name}.{key} needs {len(default)} numbers, got {len(value)}")
        else:
            value = float(value)
        numbers = value if isinstance(value, tuple) else (value,)
        if not all(math.isfinite(v) for v in numbers if isinstance(v, float)):
            raise ValueError(f"{name}.{key} must be finite, got {value!r}")
        clean[key] = value
    if clean.get("dt", 1.0) <= 0:
        raise ValueError(f"{name}.dt must be positive, got {clean['dt']}")
    return cls(**clean)
