"""A boat in a shear current: reach a disc around an obstacle, against bounded gusts.

Not in the paper, and not tuned for: one of the two problems that check the user default on
systems nobody chose its settings for (docs/ablations.md, "Two problems nobody tuned for")::

    python -m ras_torchrl env=custom env.problem=examples.shear_current:ShearCurrent algo=tabular \
        algo.control_points=3 algo.disturbance_points=2
    python -m ras_torchrl env=custom env.problem=examples.shear_current:ShearCurrent stage=all \
        eval.grid.control_points=3 eval.grid.disturbance_points=2

State ``(x, y)``; control the boat's velocity ``(u_x, u_y)`` in a box; disturbance a gust
``(d_x, d_y)``; the current flows along ``x`` at ``shear * y``::

    x' = x + dt * (u_x + shear * y + d_x)
    y' = y + dt * (u_y + d_y)

At dt 0.05 the far side of the box is 115-160 steps from the target under the grid's optimal
control (more under a learned one). Both boxes' corners hold the optimum (control-affine), so 3
control and 2 disturbance values per axis solve the grid.
"""

from __future__ import annotations

import dataclasses

import torch

from envs import Problem


@dataclasses.dataclass(frozen=True)
class ShearCurrent(Problem):
    name = "shear_current"
    state_names = ("x", "y")
    control_names = ("u_x", "u_y")
    disturbance_names = ("d_x", "d_y")

    dt: float = 0.05
    speed_max: float = 0.6  # per axis
    gust_max: float = 0.15  # per axis
    shear: float = 0.35
    target_center: tuple[float, float] = (2.0, 0.0)
    target_radius: float = 0.6
    obstacle_center: tuple[float, float] = (0.0, 0.3)
    obstacle_radius: float = 0.7
    #: the domain (and sampling) box is ``[-domain, domain]^2``
    domain: float = 3.0

    @property
    def control_bounds(self):
        return (-self.speed_max, -self.speed_max), (self.speed_max, self.speed_max)

    @property
    def disturbance_bounds(self):
        return (-self.gust_max, -self.gust_max), (self.gust_max, self.gust_max)

    @property
    def sample_bounds(self):
        return (-self.domain, -self.domain), (self.domain, self.domain)

    def _step(self, x, u, d):
        px, py = x
        return self._stack((px + self.dt * (u[0] + self.shear * py + d[0]), py + self.dt * (u[1] + d[1])))

    def _distance(self, x, center):
        px, py = self._coords(x)
        return torch.hypot(px - center[0], py - center[1])

    def target_margin(self, x):
        return self.target_radius - self._distance(x, self.target_center)

    def safety_margin(self, x):
        px, py = self._coords(x)
        obstacle = self._distance(x, self.obstacle_center) - self.obstacle_radius
        domain = torch.minimum(self.domain - px.abs(), self.domain - py.abs())
        return torch.minimum(obstacle, domain)
