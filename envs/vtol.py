"""VTOL taxi among two other VTOLs and a building (paper Sec. V-B-1; PROBLEMS.md section 3)."""

from __future__ import annotations

import dataclasses

import torch

from .problem import Problem

_AXES = ("x", "y", "z")


@dataclasses.dataclass(frozen=True)
class VTOL(Problem):
    """18-D game: ego VTOL ``(p_e, v_e)`` and two PD-controlled VTOLs ``(p_1, v_1, p_2, v_2)``.

    The wind disturbance enters the ego's x and y acceleration. The building's radius is
    added in ``l`` and ``g`` uses ``p_e`` (the paper prints ``p^2``, a typo).
    """

    name = "vtol"
    state_names = tuple(
        f"{body}_{q}{a}" for body in ("e", "1", "2") for q in ("p", "v") for a in _AXES
    )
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

    def _other(self, p, v, pbar):
        pbar = torch.tensor(pbar, dtype=p.dtype, device=p.device)
        a = torch.clamp(self.kp * (pbar - p) - self.kd * v, -self.other_accel_max, self.other_accel_max)
        return p + self.dt * v, v + self.dt * a

    def _step(self, x, u, d):
        pe, ve, p1, v1, p2, v2 = x.split(3, dim=-1)
        dt = self.dt
        wind = torch.cat((d, torch.zeros_like(d[..., :1])), dim=-1)
        acc = u + wind
        pe_n = pe + dt * ve
        ve_n = torch.clamp(ve + dt * acc, -self.ego_speed_max, self.ego_speed_max)
        p1_n, v1_n = self._other(p1, v1, self.pbar_1)
        p2_n, v2_n = self._other(p2, v2, self.pbar_2)
        return torch.cat(torch.broadcast_tensors(pe_n, ve_n, p1_n, v1_n, p2_n, v2_n), dim=-1)

    def target_margin(self, x):
        self._check_last_dim(x, self.state_dim, "state")
        pe = x[..., 0:3]
        pbar = torch.tensor(self.target_center, dtype=x.dtype, device=x.device)
        return self.target_radius - torch.linalg.vector_norm(pe - pbar, dim=-1)

    def safety_margin(self, x):
        self._check_last_dim(x, self.state_dim, "state")
        pe, p1, p2 = x[..., 0:3], x[..., 6:9], x[..., 12:15]
        two_r = 2 * self.vtol_radius
        l1 = torch.linalg.vector_norm(pe - p1, dim=-1) - two_r
        l2 = torch.linalg.vector_norm(pe - p2, dim=-1) - two_r
        b = torch.tensor(self.building_center, dtype=x.dtype, device=x.device)
        lb = torch.linalg.vector_norm(pe[..., :2] - b, dim=-1) - (self.building_radius + self.vtol_radius)
        l_dom = torch.minimum(
            torch.minimum(self.domain_xy - pe[..., 0].abs(), self.domain_xy - pe[..., 1].abs()),
            self.domain_z - pe[..., 2].abs(),
        )
        return torch.minimum(torch.minimum(l1, l2), torch.minimum(lb, l_dom))
