"""Figures of a tabular solution (paper Figs. 2 and 3), matplotlib with the Agg backend.

2-D problems are drawn whole; 3-D problems on the plane of two state dimensions ``dims`` through
the grid node nearest to ``point`` along the third (``env.slice``, default the sampling box's
centre), see :class:`Plane`.
"""

from __future__ import annotations

import dataclasses
import pathlib

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402


@dataclasses.dataclass(frozen=True)
class Plane:
    """Two grid axes ``dims`` and, for the other state dimensions, the index of a grid node."""

    dims: tuple[int, int]
    fixed: dict[int, int]  # state dim -> node index

    def index(self) -> tuple:
        return tuple(self.fixed.get(i, slice(None)) for i in range(len(self.fixed) + 2))

    def section(self, values: torch.Tensor) -> np.ndarray:
        """``values`` (grid-shaped) on the plane, as ``[dims[1], dims[0]]`` (rows = y) for pcolormesh."""
        a = values[self.index()].cpu().numpy()
        return a.T if self.dims[0] < self.dims[1] else a

    def label(self, solution) -> str:
        """``"theta = 0.08"``-style text of the fixed coordinates (empty in 2-D)."""
        names, axes = solution.problem.state_names, solution.grid.axes
        return ", ".join(f"{names[i]} = {float(axes[i][k]):.3g}" for i, k in sorted(self.fixed.items()))


def make_plane(solution, dims=(0, 1), point=None) -> Plane:
    """The plane of ``dims`` through the grid nodes nearest to ``point`` (default: the box centre)."""
    grid, n = solution.grid, len(solution.grid.shape)
    dims = tuple(int(i) for i in dims)
    if len(dims) != 2 or len(set(dims)) != 2 or not all(0 <= i < n for i in dims):
        raise ValueError(f"dims must be two distinct state indices in [0, {n}), got {dims}")
    if point is None:
        point = ((grid.low + grid.high) / 2).tolist()
    if len(point) != n:
        raise ValueError(f"point needs {n} numbers, got {len(point)}")
    fixed = {}
    for i in range(n):
        if i in dims:
            continue
        axis = grid.axes[i].double().cpu()
        gap = (axis - float(point[i])).abs()
        if grid.periodic[i]:
            period = float(grid.high[i] - grid.low[i])
            gap = torch.minimum(gap % period, period - gap % period)
        fixed[i] = int(gap.argmin())
    return Plane(dims, fixed)


def _axes(solution, plane):
    return tuple(solution.grid.axes[i].cpu().numpy() for i in plane.dims)


def _label(ax, problem, plane):
    ax.set_xlabel(problem.state_names[plane.dims[0]])
    ax.set_ylabel(problem.state_names[plane.dims[1]])


def _title(text, solution, plane):
    where = plane.label(solution)
    return f"{text}\n(slice {where})" if where else text


def value_heatmaps(solution, path: pathlib.Path, plane: Plane | None = None) -> None:
    """``H`` and ``H_g`` with their zero levels (paper Fig. 2)."""
    plane = plane or make_plane(solution)
    x, y = _axes(solution, plane)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5), constrained_layout=True)
    for ax, name, title in zip(axes, ("H", "H_g"), ("H (AS = {H = 0})", "H_g (AS = {H_g > 0})"), strict=True):
        v = plane.section(getattr(solution, name))
        vmax = max(float(np.abs(v).max()), 1e-12)
        im = ax.pcolormesh(x, y, v, shading="auto", cmap="RdBu", vmin=-vmax, vmax=vmax)
        kernel = plane.section(solution.kernel).astype(float)
        if 0 < kernel.max() and kernel.min() < 1:
            ax.contour(x, y, kernel, levels=[0.5], colors="k")
        fig.colorbar(im, ax=ax)
        ax.set_title(_title(title, solution, plane))
        _label(ax, solution.problem, plane)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _mask_contour(ax, solution, plane, mask, color, label, style="-"):
    x, y = _axes(solution, plane)
    m = plane.section(mask).astype(float)
    if 0 < m.max() and m.min() < 1:
        ax.contour(x, y, m, levels=[0.5], colors=color, linestyles=style)
    ax.plot([], [], color=color, linestyle=style, label=label)


def _regions(ax, solution, plane):
    x, y = _axes(solution, plane)
    p, nodes = solution.problem, solution.grid.points()
    target = plane.section(p.target_margin(nodes) > 0).astype(float)
    unsafe = plane.section(p.safety_margin(nodes) <= 0).astype(float)
    ax.contourf(x, y, target, levels=[0.5, 1.5], colors=["tab:green"], alpha=0.15)
    ax.contourf(x, y, unsafe, levels=[0.5, 1.5], colors=["tab:gray"], alpha=0.5)
    ax.fill([], [], color="tab:green", alpha=0.15, label="target T")
    ax.fill([], [], color="tab:gray", alpha=0.5, label="unsafe (obstacle, domain edge)")


def ras_set_figure(
    solution,
    path: pathlib.Path,
    clbf_mask=None,
    trajectory=None,
    switch_step=None,
    plane: Plane | None = None,
) -> None:
    """RAS set with the kernel, target, obstacle, CLBF set and a switching-policy trajectory (Fig. 3);
    in 3-D the trajectory is projected on the plane."""
    plane = plane or make_plane(solution)
    fig, ax = plt.subplots(figsize=(7, 5.5), constrained_layout=True)
    _regions(ax, solution, plane)
    _mask_contour(ax, solution, plane, solution.ras_set, "k", "RAS = {V > 0}")
    _mask_contour(ax, solution, plane, solution.kernel, "tab:green", "AS = {H_g > 0}")
    if clbf_mask is not None:
        _mask_contour(ax, solution, plane, clbf_mask, "tab:purple", "CLBF set", "--")
    if trajectory is not None:
        t = trajectory.cpu().numpy()[:, list(plane.dims)]
        k = len(t) if switch_step is None else switch_step + 1
        ax.plot(t[:k, 0], t[:k, 1], ".-", color="tab:blue", ms=3, label="pi_V (reach)")
        ax.plot(t[k - 1 :, 0], t[k - 1 :, 1], ".-", color="tab:orange", ms=3, label="pi_H (stay)")
        ax.plot(t[0, 0], t[0, 1], "o", color="tab:blue")
    ax.legend(loc="lower left", fontsize=8)
    ax.set_title(
        _title("RAS set and a switching-policy trajectory vs worst-case disturbance", solution, plane)
    )
    _label(ax, solution.problem, plane)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def ra_vs_ras_figure(solution, path: pathlib.Path, plane: Plane | None = None) -> None:
    """The RA baseline's set against the RAS set."""
    plane = plane or make_plane(solution)
    fig, ax = plt.subplots(figsize=(7, 5.5), constrained_layout=True)
    _regions(ax, solution, plane)
    _mask_contour(ax, solution, plane, solution.ra_set, "tab:red", "RA = {V_RA > 0}", "--")
    _mask_contour(ax, solution, plane, solution.ras_set, "k", "RAS = {V > 0}")
    _mask_contour(ax, solution, plane, solution.kernel, "tab:green", "AS")
    ax.legend(loc="lower left", fontsize=8)
    ax.set_title(_title("RA (reach T once) vs RAS (reach T and stay)", solution, plane))
    _label(ax, solution.problem, plane)
    fig.savefig(path, dpi=120)
    plt.close(fig)
