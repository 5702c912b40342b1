"""Regular state grids and multilinear interpolation on them.

The grid covers the problem's sampling box (for the double integrator the domain box).
Non-periodic axes include both end points; periodic axes (``problem.angle_dims``) have
``n`` points ``low + i * (high - low) / n`` and wrap. A successor is interpolated from the
``2**state_dim`` grid nodes around it (the semi-Lagrangian scheme); successors outside a
non-periodic axis are evaluated at the clamped point and flagged, so the Bellman backup can
count them as failures ("leaving the grid = failure").
"""

from __future__ import annotations

import dataclasses
import itertools
import warnings

import torch


@dataclasses.dataclass(frozen=True)
class Grid:
    """A regular grid: ``axes[i]`` holds the coordinates along state dimension ``i``."""

    axes: tuple[torch.Tensor, ...]
    periodic: tuple[bool, ...]

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(len(a) for a in self.axes)

    @property
    def num_nodes(self) -> int:
        return int(torch.tensor(self.shape).prod())

    @property
    def low(self) -> torch.Tensor:
        return torch.stack([a[0] for a in self.axes])

    @property
    def spacing(self) -> torch.Tensor:
        return torch.stack([a[1] - a[0] for a in self.axes])

    @property
    def high(self) -> torch.Tensor:
        """The end of each axis: the last node, or for periodic axes ``low + n * spacing``."""
        last = torch.stack([a[-1] for a in self.axes])
        return torch.where(torch.tensor(self.periodic, device=last.device), last + self.spacing, last)

    def points(self) -> torch.Tensor:
        """All nodes, shape ``(*shape, state_dim)`` (``ij`` indexing)."""
        return torch.stack(torch.meshgrid(*self.axes, indexing="ij"), dim=-1)

    def node_volume(self) -> torch.Tensor:
        """Volume each node stands for (trapezoid rule: half a cell per face on a non-periodic edge)."""
        weights = []
        for axis, periodic in zip(self.axes, self.periodic, strict=True):
            w = torch.full_like(axis, float(axis[1] - axis[0]))
            if not periodic:
                w[0] = w[-1] = w[0] / 2
            weights.append(w)
        return torch.stack(torch.meshgrid(*weights, indexing="ij"), dim=-1).prod(-1)

    def volume(self, mask: torch.Tensor) -> float:
        """Volume of the set of nodes where ``mask`` is true."""
        return float((self.node_volume() * mask.to(self.axes[0].dtype)).sum())


def make_grid(problem, resolution, dtype=torch.float32, device="cpu") -> Grid:
    """The grid over ``problem``'s sampling box with ``resolution`` nodes per axis (int or sequence)."""
    if problem.state_dim not in (2, 3):
        raise ValueError(f"{problem.name}: the grid solver handles state_dim 2 or 3, got {problem.state_dim}")
    dim = problem.state_dim
    res = [int(resolution)] * dim if isinstance(resolution, int) else [int(r) for r in resolution]
    if len(res) != dim or min(res) < 3:
        raise ValueError(f"resolution must give >= 3 nodes for each of {dim} axes, got {resolution}")
    low, high = problem._box("sample", torch.float64, "cpu")
    axes, periodic = [], []
    for i, n in enumerate(res):
        is_angle = i in problem.angle_dims
        if is_angle:
            axis = low[i] + (high[i] - low[i]) * torch.arange(n, dtype=torch.float64) / n
        else:
            axis = torch.linspace(float(low[i]), float(high[i]), n, dtype=torch.float64)
        axes.append(axis.to(dtype=dtype, device=device))
        periodic.append(is_angle)
    return Grid(tuple(axes), tuple(periodic))


@dataclasses.dataclass(frozen=True)
class Stencil:
    """Interpolation weights of a batch of points: ``value(p) = sum_c weight[c] * values.flat[index[c]]``.

    ``outside`` is the distance (>= 0) by which a point lies beyond the grid's non-periodic faces.
    """

    index: torch.Tensor  # (2**n, *batch) long
    weight: torch.Tensor  # (2**n, *batch)
    outside: torch.Tensor  # (*batch,)

    def __call__(self, values: torch.Tensor) -> torch.Tensor:
        """Multilinear interpolation of the node ``values`` (shape ``grid.shape``) at the points."""
        return (values.reshape(-1)[self.index] * self.weight).sum(0)

    def matrix(self, num_nodes: int) -> torch.Tensor:
        """The interpolation as a sparse CSR matrix ``(num_points, num_nodes)`` (faster when reused)."""
        corners = self.index.shape[0]
        cols = self.index.reshape(corners, -1).T.reshape(-1)
        rows = torch.arange(0, cols.numel() + 1, corners, device=cols.device)
        vals = self.weight.reshape(corners, -1).T.reshape(-1)
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="Sparse CSR tensor support is in beta")
            return torch.sparse_csr_tensor(
                rows, cols, vals, (cols.numel() // corners, num_nodes), check_invariants=False
            )


def stencil(grid: Grid, points: torch.Tensor) -> Stencil:
    """The multilinear interpolation stencil of ``points`` (shape ``(*batch, state_dim)``) on ``grid``."""
    points = points.to(grid.axes[0].dtype)
    low, h = grid.low, grid.spacing
    lower, upper, frac, outside = (
        [],
        [],
        [],
        torch.zeros(points.shape[:-1], dtype=points.dtype, device=points.device),
    )
    for i, (n, periodic) in enumerate(zip(grid.shape, grid.periodic, strict=True)):
        s = (points[..., i] - low[i]) / h[i]
        if periodic:
            i0 = torch.floor(s)
            t = s - i0
            i0 = torch.remainder(i0.long(), n)
            i1 = torch.remainder(i0 + 1, n)
        else:
            outside = torch.maximum(outside, torch.clamp(-s, min=0) * h[i])
            outside = torch.maximum(outside, torch.clamp(s - (n - 1), min=0) * h[i])
            s = s.clamp(0, n - 1)
            i0 = torch.floor(s).long().clamp(0, n - 2)
            t = s - i0
            i1 = i0 + 1
        lower.append(i0)
        upper.append(i1)
        frac.append(t)
    strides = [int(torch.tensor(grid.shape[i + 1 :]).prod()) for i in range(len(grid.shape))]
    index, weight = [], []
    for corner in itertools.product((0, 1), repeat=len(grid.shape)):
        idx = sum((upper[i] if c else lower[i]) * strides[i] for i, c in enumerate(corner))
        w = torch.ones_like(frac[0])
        for i, c in enumerate(corner):
            w = w * (frac[i] if c else 1 - frac[i])
        index.append(idx)
        weight.append(w)
    return Stencil(torch.stack(index), torch.stack(weight), outside)
