"""A user-defined problem: a Dubins car in wind that must reach a disc, stay in it, and avoid an obstacle.

Not in the paper. It lives outside the package and runs everywhere a built-in problem runs::

    python -m ras_torchrl env=custom env.problem=examples.dubins_wind:DubinsWind algo=tabular
    python -m ras_torchrl env=custom env.problem=examples.dubins_wind:DubinsWind stage=all
    python -m ras_torchrl env=custom env.problem=examples.dubins_wind:DubinsWind +env.overrides.wind_max=0.1

State ``(x, y, theta)`` (``theta`` periodic), control the turn rate ``omega``, disturbance the wind
velocity ``(w_x, w_y)``, which is added to the position update; the speed is constant::

    x' = x + dt * (speed * cos(theta) + w_x)
    y' = y + dt * (speed * sin(theta) + w_y)
    theta' = wrap(theta + dt * omega)

A constant-speed car can stay in a disc only by circling in it: the turning radius
``speed / omega_max`` (0.5 here) plus the drift of a worst-case wind over a turn must fit in the
target disc (radius 1.5). The grid solution at 41 points per axis has a non-empty kernel.
"""

from __future__ import annotations

import dataclasses
import math

import torch

from envs import Problem, wrap_angle


@dataclasses.dataclass(frozen=True)
class DubinsWind(Problem):
    name = "dubins_wind"
    state_names = ("x", "y", "theta")
    control_names = ("omega",)
    disturbance_names = ("wind_x", "wind_y")
    angle_dims = (2,)

    dt: float = 0.2
    speed: float = 1.0
    omega_max: float = 2.0  # turning radius speed / omega_max = 0.5
    wind_max: float = 0.15  # per axis
    target_center: tuple[float, float] = (1.5, 1.5)
    target_radius: float = 2.0
    obstacle_center: tuple[float, float] = (-1.5, -1.5)
    obstacle_radius: float = 1.0
    #: the domain (and sampling) box of (x, y) is ``[-domain, domain]^2``
    domain: float = 4.0

    @property
    def control_bounds(self):
        return (-self.omega_max,), (self.omega_max,)

    @property
    def disturbance_bounds(self):
        return (-self.wind_max, -self.wind_max), (self.wind_max, self.wind_max)

    @property
    def sample_bounds(self):
        return (-self.domain, -self.domain, -math.pi), (self.domain, self.domain, math.pi)

    def _step(self, x, u, d):
        # coordinate-first: x is (3, *B), u is (1, *B), d is (2, *B), already clipped to their boxes
        px, py, th = x
        return self._stack(
            (
                px + self.dt * (self.speed * torch.cos(th) + d[0]),
                py + self.dt * (self.speed * torch.sin(th) + d[1]),
                wrap_angle(th + self.dt * u[0]),
            )
        )

    def _distance(self, x, center):
        px, py, _ = self._coords(x)
        return torch.hypot(px - center[0], py - center[1])

    def target_margin(self, x):
        return self.target_radius - self._distance(x, self.target_center)

    def safety_margin(self, x):
        px, py, _ = self._coords(x)
        obstacle = self._distance(x, self.obstacle_center) - self.obstacle_radius
        domain = torch.minimum(self.domain - px.abs(), self.domain - py.abs())
        return torch.minimum(obstacle, domain)
