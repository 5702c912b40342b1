"""A cart whose thrust lags its command: park it in a box around the origin, never enter a speed trap.

Not in the paper, and not tuned for: written after the defaults were set, to check them on a
system of another kind (a chain of integrators, no angles, a 3-D state whose third coordinate the
control reaches only through a lag)::

    python -m ras_torchrl env=custom env.problem=examples.lagged_cart:LaggedCart algo=tabular
    python -m ras_torchrl env=custom env.problem=examples.lagged_cart:LaggedCart stage=all

State ``(p, v, a)``: position, velocity and the thrust's acceleration; control the commanded
acceleration ``u``, disturbance a force ``d`` on the velocity; the thrust follows the command with
time constant ``lag``::

    p' = p + dt * v
    v' = v + dt * (a + d)
    a' = a + dt * (u - a) / lag

The target is ``|p| < 0.5, |v| < 0.4``; an obstacle in the ``(p, v)`` plane (a disc around
``(-1.5, 0.5)``: that stretch of track taken too fast) and the box bound the safe set. At dt 0.05 a
step moves the state by less than a cell of the 3-D grid's default 41 points per axis, and the
grid's RAS set grows with its resolution (25.5, 28.8 and 31.9 of the box's 48 at 41, 61 and 101
points): compare with ``eval.grid.three_d.resolution=101`` (docs/ablations.md, "A problem written
after the defaults").
"""

from __future__ import annotations

import dataclasses

import torch

from envs import Problem


@dataclasses.dataclass(frozen=True)
class LaggedCart(Problem):
    name = "lagged_cart"
    state_names = ("p", "v", "a")
    control_names = ("u",)
    disturbance_names = ("d",)

    dt: float = 0.05
    lag: float = 0.4
    u_max: float = 1.0
    d_max: float = 0.2
    target_p: float = 0.5
    target_v: float = 0.4
    trap_center: tuple[float, float] = (-1.5, 0.5)
    trap_radius: float = 0.5
    p_box: float = 3.0
    v_box: float = 2.0

    @property
    def control_bounds(self):
        return (-self.u_max,), (self.u_max,)

    @property
    def disturbance_bounds(self):
        return (-self.d_max,), (self.d_max,)

    @property
    def sample_bounds(self):
        return (-self.p_box, -self.v_box, -self.u_max), (self.p_box, self.v_box, self.u_max)

    def _step(self, x, u, d):
        p, v, a = x
        return self._stack((p + self.dt * v, v + self.dt * (a + d[0]), a + self.dt * (u[0] - a) / self.lag))

    def target_margin(self, x):
        p, v, _ = self._coords(x)
        return torch.minimum(self.target_p - p.abs(), self.target_v - v.abs())

    def safety_margin(self, x):
        p, v, _ = self._coords(x)
        trap = torch.hypot(p - self.trap_center[0], v - self.trap_center[1]) - self.trap_radius
        box = torch.minimum(self.p_box - p.abs(), self.v_box - v.abs())
        return torch.minimum(trap, box)
