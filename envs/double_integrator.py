"""Double integrator (paper Sec. V-A, Claim 1; constants in PROBLEMS.md section 1)."""

from __future__ import annotations

import dataclasses

import torch

from .problem import Problem


@dataclasses.dataclass(frozen=True)
class DoubleIntegrator(Problem):
    """Cart on a track: ``x1' = x1 + dt*x2 + dt^2*(u+d)``, ``x2' = x2 + dt*(u+d)``.

    The ``dt^2`` (not ``dt^2/2``) is as printed in the paper. The obstacle is at +3,
    following the paper's formula (its text says -3).
    """

    name = "double_integrator"
    state_names = ("x1", "x2")
    control_names = ("u",)
    disturbance_names = ("d",)

    dt: float = 0.1
    u_max: float = 3.0
    d_max: float = 2.0
    target_center: float = 0.0
    target_radius: float = 1.0
    obstacle_center: float = 3.0
    obstacle_radius: float = 1.0
    #: the domain (and sampling) box is ``[-domain, domain]^2``
    domain: float = 5.0

    @property
    def control_bounds(self):
        return (-self.u_max,), (self.u_max,)

    @property
    def disturbance_bounds(self):
        return (-self.d_max,), (self.d_max,)

    @property
    def sample_bounds(self):
        return (-self.domain, -self.domain), (self.domain, self.domain)

    def _step(self, x, u, d):
        x1, x2 = x
        a = u[0] + d[0]
        return self._stack((x1 + self.dt * x2 + self.dt**2 * a, x2 + self.dt * a))

    def target_margin(self, x):
        x1 = self._coords(x)[0]
        return self.target_radius - (x1 - self.target_center).abs()

    def safety_margin(self, x):
        x1, x2 = self._coords(x)
        obstacle = (x1 - self.obstacle_center).abs() - self.obstacle_radius
        domain = torch.minimum(self.domain - x1.abs(), self.domain - x2.abs())
        return torch.minimum(obstacle, domain)
