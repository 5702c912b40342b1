"""Figures of a 2-D tabular solution (paper Figs. 2 and 3), matplotlib with the Agg backend."""

from __future__ import annotations

import pathlib

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def _axes(solution):
    x, y = (a.cpu().numpy() for a in solution.grid.axes[:2])
    return x, y


def _label(ax, problem):
    ax.set_xlabel(problem.state_names[0])
    ax.set_ylabel(problem.state_names[1])


def value_heatmaps(solution, path: pathlib.Path) -> None:
    """``H`` and ``H_g`` with their zero levels (paper Fig. 2)."""
    x, y = _axes(solution)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5), constrained_layout=True)
    for ax, name, title in zip(axes, ("H", "H_g"), ("H (AS = {H = 0})", "H_g (AS = {H_g > 0})"), strict=True):
        v = getattr(solution, name).cpu().numpy().T
        im = ax.pcolormesh(x, y, v, shading="auto", cmap="RdBu", vmin=-np.abs(v).max(), vmax=np.abs(v).max())
        ax.contour(x, y, solution.kernel.cpu().numpy().T.astype(float), levels=[0.5], colors="k")
        fig.colorbar(im, ax=ax)
        ax.set_title(title)
        _label(ax, solution.problem)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _mask_contour(ax, solution, mask, color, label, style="-"):
    x, y = _axes(solution)
    ax.contour(x, y, mask.cpu().numpy().T.astype(float), levels=[0.5], colors=color, linestyles=style)
    ax.plot([], [], color=color, linestyle=style, label=label)


def _regions(ax, solution):
    x, y = _axes(solution)
    p, nodes = solution.problem, solution.grid.points()
    target = (p.target_margin(nodes) > 0).cpu().numpy().T
    unsafe = (p.safety_margin(nodes) <= 0).cpu().numpy().T
    ax.contourf(x, y, target.astype(float), levels=[0.5, 1.5], colors=["tab:green"], alpha=0.15)
    ax.contourf(x, y, unsafe.astype(float), levels=[0.5, 1.5], colors=["tab:gray"], alpha=0.5)
    ax.fill([], [], color="tab:green", alpha=0.15, label="target T")
    ax.fill([], [], color="tab:gray", alpha=0.5, label="unsafe (obstacle, domain edge)")


def ras_set_figure(solution, path: pathlib.Path, clbf_mask=None, trajectory=None, switch_step=None) -> None:
    """RAS set with the kernel, target, obstacle, CLBF set and a switching-policy trajectory (Fig. 3)."""
    fig, ax = plt.subplots(figsize=(7, 5.5), constrained_layout=True)
    _regions(ax, solution)
    _mask_contour(ax, solution, solution.ras_set, "k", "RAS = {V > 0}")
    _mask_contour(ax, solution, solution.kernel, "tab:green", "AS = {H_g > 0}")
    if clbf_mask is not None:
        _mask_contour(ax, solution, clbf_mask, "tab:purple", "CLBF set", "--")
    if trajectory is not None:
        t = trajectory.cpu().numpy()
        k = len(t) if switch_step is None else switch_step + 1
        ax.plot(t[:k, 0], t[:k, 1], ".-", color="tab:blue", ms=3, label="pi_V (reach)")
        ax.plot(t[k - 1 :, 0], t[k - 1 :, 1], ".-", color="tab:orange", ms=3, label="pi_H (stay)")
        ax.plot(t[0, 0], t[0, 1], "o", color="tab:blue")
    ax.legend(loc="lower left", fontsize=8)
    ax.set_title("RAS set and a switching-policy trajectory vs worst-case disturbance")
    _label(ax, solution.problem)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def ra_vs_ras_figure(solution, path: pathlib.Path) -> None:
    """The RA baseline's set against the RAS set."""
    fig, ax = plt.subplots(figsize=(7, 5.5), constrained_layout=True)
    _regions(ax, solution)
    _mask_contour(ax, solution, solution.ra_set, "tab:red", "RA = {V_RA > 0}", "--")
    _mask_contour(ax, solution, solution.ras_set, "k", "RAS = {V > 0}")
    _mask_contour(ax, solution, solution.kernel, "tab:green", "AS")
    ax.legend(loc="lower left", fontsize=8)
    ax.set_title("RA (reach T once) vs RAS (reach T and stay)")
    _label(ax, solution.problem)
    fig.savefig(path, dpi=120)
    plt.close(fig)
