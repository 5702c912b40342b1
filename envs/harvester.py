"""Tractor unloading a moving combine harvester (paper Sec. V-B-2; PROBLEMS.md section 2)."""

from __future__ import annotations

import dataclasses
import math

import torch

from .problem import Problem, wrap_angle


@dataclasses.dataclass(frozen=True)
class Harvester(Problem):
    """5-D nonlinear tractor/harvester game.

    State ``(x1, x2, theta, v, x5)``: offsets tractor->harvester, tractor heading and speed,
    and the disturbance-driven part of the harvester's speed. The crops-in-front term
    ``l2`` uses ``max`` (the paper prints ``min``, which would forbid a half-plane).
    """

    name = "harvester"
    state_names = ("x1", "x2", "theta", "v", "x5")
    control_names = ("heading_rate", "acceleration")
    disturbance_names = ("harvester_acceleration",)
    angle_dims = (2,)

    dt: float = 0.1
    harvester_speed: float = 1.0  # v_c
    tractor_radius: float = 0.4  # r2
    harvester_radius: float = 0.4  # r3
    target_center: tuple[float, float] = (0.0, -2.0)
    target_radius: float = 1.5  # r1
    heading_rate_max: float = 1.5
    acceleration_max: float = 3.0
    speed_max: float = 3.0
    d_max: float = 1.0
    x5_max: float = 1.0
    #: crops in front of the harvester: ``|x1 - crop_center| - crop_half_length``
    crop_center: float = 50.0
    crop_half_length: float = 50.0
    #: domain box of the safety margin: ``|x1| < domain_x1``, ``x2 > domain_x2_min``
    domain_x1: float = 6.0
    domain_x2_min: float = -8.0

    @property
    def control_bounds(self):
        return (-self.heading_rate_max, -self.acceleration_max), (
            self.heading_rate_max,
            self.acceleration_max,
        )

    @property
    def disturbance_bounds(self):
        return (-self.d_max,), (self.d_max,)

    @property
    def sample_bounds(self):
        return (-5.0, -6.0, -math.pi, -self.speed_max, 0.0), (
            5.0,
            1.0,
            math.pi,
            self.speed_max,
            self.x5_max,
        )

    def _step(self, x, u, d):
        x1, x2, th, v, x5 = x
        dt = self.dt
        return self._stack(
            (
                x1 + dt * (torch.cos(th) * v - x5 - self.harvester_speed),
                x2 + dt * torch.sin(th) * v,
                wrap_angle(th + dt * u[0]),
                torch.clamp(v + dt * u[1], -self.speed_max, self.speed_max),
                torch.clamp(x5 + dt * d[0], 0.0, self.x5_max),
            )
        )

    def target_margin(self, x):
        x1, x2 = self._coords(x)[:2]
        cx, cy = self.target_center
        return self.target_radius - torch.hypot(x1 - cx, x2 - cy)

    def safety_margin(self, x):
        x1, x2 = self._coords(x)[:2]
        r2, r3 = self.tractor_radius, self.harvester_radius
        l1 = -x2 - r2 + 2 * r3
        l2 = torch.maximum((x1 - self.crop_center).abs() - self.crop_half_length, x2.abs() - (r2 + r3))
        l3 = torch.hypot(x1, x2) - (r2 + r3)
        l_dom = torch.minimum(self.domain_x1 - x1.abs(), x2 - self.domain_x2_min)
        return torch.minimum(torch.minimum(l1, l2), torch.minimum(l3, l_dom))
