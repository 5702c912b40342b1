"""VTOL taxi among two other VTOLs and a building (paper Sec. V-B-1; PROBLEMS.md section 3)."""

from __future__ import annotations

import dataclasses

import torch

from .problem import Problem

_AXES = ("x", "y", "z")


def _norm(v: torch.Tensor) -> torch.Tensor:
    """Euclidean norm over the leading (coordinate) dim (``linalg.vector_norm(dim=0)`` is ~30x slower)."""
    return (v * v).sum(0).sqrt()


@dataclasses.dataclass(frozen=True)
class VTOL(Problem):
    """18-D game: ego VTOL ``(p_e, v_e)`` and two PD-controlled VTOLs ``(p_1, v_1, p_2, v_2)``.

    The wind disturbance enters the ego's x and y acceleration. The building's radius is
    added in ``l`` and ``g`` uses ``p_e`` (the paper prints ``p^2``, a typo).
    """

    name = "vtol"
    state_names = tuple(f"{body}_{q}{a}" for body in ("e", "1", "2") for q in ("p", "v") for a in _AXES)
    control_names = ("ax", "ay", "az")
    disturbance_names = ("wind_x", "wind_y")

    dt: float = 0.1
    u_max: float = 1.0
    d_max: float = 0.3
    ego_speed_max: float = 2.0
    kp: float = 1.0
    kd: float = 2.0
    other_accel_max: float = 0.5
    pbar_1: tuple[float, float, float] = (1.5, 1.5, 0.0)
    pbar_2: tuple[float, float, float] = (-1.5, 1.0, 0.0)
    vtol_radius: float = 0.15  # r_d
    building_center: tuple[float, float] = (1.5, 0.0)  # b
    building_radius: float = 0.3  # r_b
    target_center: tuple[float, float, float] = (0.0, 0.0, 0.0)  # pbar
    target_radius: float = 0.5  # rbar
    domain_xy: float = 3.0
    domain_z: float = 1.0

    @property
    def control_bounds(self):
        return (-self.u_max,) * 3, (self.u_max,) * 3

    @property
    def disturbance_bounds(self):
        return (-self.d_max,) * 2, (self.d_max,) * 2

    @property
    def sample_bounds(self):
        s = self.ego_speed_max
        low = (-3.0, -3.0, -1.0, -s, -s, -s, 1.0, 1.0, -1.0) + (-0.5,) * 3
        low += (-3.0, -3.0, -1.0) + (-0.5,) * 3
        high = (3.0, 3.0, 1.0, s, s, s, 3.0, 3.0, 1.0) + (0.5,) * 3
        high += (-1.0, 3.0, 1.0) + (0.5,) * 3
        return low, high

    def _column(self, name: str, values, like: torch.Tensor) -> torch.Tensor:
        """A constant shaped to broadcast against coordinate-first tensors like ``like``."""
        c = self._const(name, values, like.dtype, like.device)
        return c.view(*c.shape, *([1] * (like.ndim - 1)))

    def _step(self, x, u, d):
        batch = x.shape[1:]
        bodies = x.reshape(6, 3, *batch)  # p_e, v_e, p_1, v_1, p_2, v_2
        pe, ve = bodies[0], bodies[1]
        p_o, v_o = bodies[2::2], bodies[3::2]  # the two other VTOLs, [2, 3, *B]
        pbar = self._column("pbar_others", (self.pbar_1, self.pbar_2), pe)
        a_o = torch.clamp(self.kp * (pbar - p_o) - self.kd * v_o, -self.other_accel_max, self.other_accel_max)
        p_o = p_o + self.dt * v_o
        v_o = v_o + self.dt * a_o
        acc = torch.cat((u[:2] + d, u[2:]), dim=0)  # wind on the ego's x and y acceleration
        pe = pe + self.dt * ve
        ve = torch.clamp(ve + self.dt * acc, -self.ego_speed_max, self.ego_speed_max)
        out = torch.stack((pe, ve, p_o[0], v_o[0], p_o[1], v_o[1]), dim=0)
        return out.reshape(18, *batch).movedim(0, -1)

    def target_margin(self, x):
        pe = self._coords(x)[0:3]
        pbar = self._column("target_center", self.target_center, pe)
        return self.target_radius - _norm(pe - pbar)

    def safety_margin(self, x):
        c = self._coords(x)
        pe, p1, p2 = c[0:3], c[6:9], c[12:15]
        two_r = 2 * self.vtol_radius
        l1 = _norm(pe - p1) - two_r
        l2 = _norm(pe - p2) - two_r
        b = self._column("building_center", self.building_center, pe[:2])
        lb = _norm(pe[:2] - b) - (self.building_radius + self.vtol_radius)
        l_dom = torch.minimum(
            torch.minimum(self.domain_xy - pe[0].abs(), self.domain_xy - pe[1].abs()),
            self.domain_z - pe[2].abs(),
        )
        return torch.minimum(torch.minimum(l1, l2), torch.minimum(lb, l_dom))
