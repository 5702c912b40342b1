"""The three RAS problems of the paper, as batched torch functions, PettingZoo and TorchRL envs.

>>> import envs
>>> problem = envs.get_problem("harvester")
>>> par_env = envs.make_parallel_env("harvester", max_steps=200)
>>> env = envs.make_torchrl_env("harvester", num_envs=1024)

Your own problem: a subclass of ``envs.Problem`` in your module, ``envs.register_problem(MyProblem)``
(checked by ``envs.validate_problem``), then ``envs.get_problem(MyProblem.name)`` and the envs above
by its name; on the command line ``env=custom env.problem=my_module:MyProblem``.

The PettingZoo and TorchRL views are imported on first use: ``import envs`` needs only torch.
"""

import importlib

from .custom import (
    ProblemError,
    load_problem_class,
    problem_from_config,
    register_problem,
    validate_problem,
)
from .problem import Problem, wrap_angle
from .registry import PROBLEMS, get_problem, problem_class

_LAZY = {
    "RASParallelEnv": ".parallel",
    "make_parallel_env": ".parallel",
    "RASTorchRLEnv": ".torchrl_env",
    "make_torchrl_env": ".torchrl_env",
}

__all__ = [
    "PROBLEMS",
    "Problem",
    "ProblemError",
    "get_problem",
    "load_problem_class",
    "problem_class",
    "problem_from_config",
    "register_problem",
    "validate_problem",
    "wrap_angle",
    *_LAZY,
]


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name], __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))
