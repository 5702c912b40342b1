"""Grid (tabular) solver for the RAS value functions, the polygon oracle and the CLBF baseline.

>>> import envs
>>> from ras_torchrl.tabular import solve
>>> solution = solve(envs.get_problem("double_integrator"), resolution=101)
>>> sorted(solution.volumes())[:2]
['as_volume', 'ra_volume']
"""

from .solver import TabularSolution, solve, solve_from_config, value_iteration

__all__ = ["TabularSolution", "solve", "solve_from_config", "value_iteration"]
