"""The three RAS problems of the paper, as batched torch functions, PettingZoo and TorchRL envs.

>>> import envs
>>> problem = envs.get_problem("harvester")
>>> par_env = envs.make_parallel_env("harvester", max_steps=200)
>>> env = envs.make_torchrl_env("harvester", num_envs=1024)
"""

from .problem import Problem, wrap_angle
from .registry import PROBLEMS, get_problem, problem_class

__all__ = ["PROBLEMS", "Problem", "get_problem", "problem_class", "wrap_angle"]
