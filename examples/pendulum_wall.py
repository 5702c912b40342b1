"""A torque-limited pendulum beside a wall: swing up, hold it upright, never touch the wall.

Not in the paper, and not tuned for: one of the two problems that check the user default on
systems nobody chose its settings for (docs/ablations.md, "Two problems nobody tuned for")::

    python -m ras_torchrl env=custom env.problem=examples.pendulum_wall:PendulumWall algo=tabular
    python -m ras_torchrl env=custom env.problem=examples.pendulum_wall:PendulumWall stage=all

State ``(theta, omega)`` with ``theta = 0`` upright (periodic); control a torque, disturbance a
torque, both bounded::

    omega' = omega + dt * (sin(theta) - damping * omega + u + d)
    theta' = wrap(theta + dt * omega')

The torque cannot lift the pendulum from hanging (``u_max < 1``): it must pump energy, and on one
side a wall (an angle band) cuts the swing short, so from hanging it swings up the long way. The
target is a box around upright; the kernel is the part of it where ``u_max - d_max`` outweighs
gravity. The safe set also bounds the speed.
"""

from __future__ import annotations

import dataclasses
import math

import torch

from envs import Problem, wrap_angle


@dataclasses.dataclass(frozen=True)
class PendulumWall(Problem):
    name = "pendulum_wall"
    state_names = ("theta", "omega")
    control_names = ("torque",)
    disturbance_names = ("disturbance_torque",)
    angle_dims = (0,)

    dt: float = 0.1
    u_max: float = 0.7
    d_max: float = 0.1
    damping: float = 0.05
    target_theta: float = 0.5  # the target: |theta| < target_theta and |omega| < target_omega
    target_omega: float = 0.8
    omega_limit: float = 2.2  # safe: |omega| < omega_limit
    wall: tuple[float, float] = (1.9, 2.5)  # unsafe angle band (rad)
    omega_box: float = 2.5  # the sampling box's omega half-width

    @property
    def control_bounds(self):
        return (-self.u_max,), (self.u_max,)

    @property
    def disturbance_bounds(self):
        return (-self.d_max,), (self.d_max,)

    @property
    def sample_bounds(self):
        return (-math.pi, -self.omega_box), (math.pi, self.omega_box)

    def _step(self, x, u, d):
        th, om = x
        om_next = om + self.dt * (torch.sin(th) - self.damping * om + u[0] + d[0])
        return self._stack((wrap_angle(th + self.dt * om_next), om_next))

    def target_margin(self, x):
        th, om = self._coords(x)
        # omega's margin halved: both terms in comparable units near the box's corners
        return torch.minimum(self.target_theta - th.abs(), 0.5 * (self.target_omega - om.abs()))

    def safety_margin(self, x):
        th, om = self._coords(x)
        lo, hi = self.wall
        wall = (th - 0.5 * (lo + hi)).abs() - 0.5 * (hi - lo)
        return torch.minimum(wall, self.omega_limit - om.abs())
