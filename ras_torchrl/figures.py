"""Figures of learned sets: a 2-D slice of the state space with the learned AS, RAS and RA sets,
the target and the unsafe region (and, for 2-D problems, the tabular sets for comparison)."""

from __future__ import annotations

import pathlib
from collections.abc import Callable

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import torch  # noqa: E402

from envs import Problem  # noqa: E402

SET_STYLES = {"AS": "tab:green", "RAS": "k", "RA": "tab:red"}


def slice_points(problem: Problem, point, dims=(0, 1), resolution: int = 201) -> tuple:
    """States on the plane through ``point`` spanned by ``dims``, over the sampling box."""
    low, high = problem.sample_low, problem.sample_high
    a = torch.linspace(float(low[dims[0]]), float(high[dims[0]]), resolution)
    b = torch.linspace(float(low[dims[1]]), float(high[dims[1]]), resolution)
    x = torch.tensor(point, dtype=torch.float32).expand(resolution, resolution, problem.state_dim).clone()
    x[..., dims[0]], x[..., dims[1]] = torch.meshgrid(a, b, indexing="ij")
    return a, b, x


def draw_regions(ax, problem: Problem, point, dims=(0, 1), resolution: int = 201) -> tuple:
    """The target T (green) and the unsafe set (gray) on the slice through ``point`` spanned by
    ``dims``, axes labelled; returns :func:`slice_points` (axes as numpy arrays)."""
    a, b, x = slice_points(problem, point, dims, resolution)
    a, b = a.numpy(), b.numpy()
    target = (problem.target_margin(x) > 0).float().numpy().T
    unsafe = (problem.safety_margin(x) <= 0).float().numpy().T
    ax.contourf(a, b, target, levels=[0.5, 1.5], colors=["tab:green"], alpha=0.15)
    ax.contourf(a, b, unsafe, levels=[0.5, 1.5], colors=["tab:gray"], alpha=0.5)
    ax.fill([], [], color="tab:green", alpha=0.15, label="target T")
    ax.fill([], [], color="tab:gray", alpha=0.5, label="unsafe")
    ax.set_xlabel(problem.state_names[dims[0]])
    ax.set_ylabel(problem.state_names[dims[1]])
    return a, b, x


def learned_sets_figure(
    problem: Problem,
    sets: dict[str, Callable[[torch.Tensor], torch.Tensor]],
    path: pathlib.Path,
    point,
    dims=(0, 1),
    reference: dict[str, Callable[[torch.Tensor], torch.Tensor]] | None = None,
    title: str = "",
    device="cpu",
    filled: dict[str, tuple[Callable[[torch.Tensor], torch.Tensor], str]] | None = None,
) -> None:
    """Contours of ``sets`` (name -> membership function of states) on a slice through ``point``;
    the ``reference`` sets (same form, e.g. the tabular solution's) are drawn dashed, the
    ``filled`` ones (name -> (membership, colour), e.g. certified cells) as shaded regions."""
    fig, ax = plt.subplots(figsize=(7, 5.5), constrained_layout=True)
    a, b, x = draw_regions(ax, problem, point, dims, resolution=401 if filled else 201)
    for name, (member, color) in (filled or {}).items():
        mask = member(x.to(device)).float().cpu().numpy().T
        if mask.max() > 0:
            ax.contourf(a, b, mask, levels=[0.5, 1.5], colors=[color], alpha=0.45)
        ax.fill([], [], color=color, alpha=0.45, label=name)
    layers = [(sets, "-", "learned"), (reference or {}, "--", "grid")]
    with torch.no_grad():
        for members, style, origin in layers:
            for name, member in members.items():
                mask = member(x.to(device)).float().cpu().numpy().T
                color = SET_STYLES.get(name, "tab:blue")
                if 0 < mask.max() and mask.min() < 1:
                    ax.contour(a, b, mask, levels=[0.5], colors=color, linestyles=style)
                ax.plot([], [], color=color, linestyle=style, label=f"{origin} {name}")
    ax.legend(loc="lower left", fontsize=8)
    ax.set_title(title or f"{problem.name}: learned sets")
    fig.savefig(path, dpi=120)
    plt.close(fig)


def tubes_figure(problem: Problem, cert, path, point, dims=(0, 1)) -> None:
    """``certificate.png`` of a ``TubeCertificate`` (:mod:`.verification.tubes`): the start boxes'
    centres on the slice ``dims`` through ``point`` by what they certify, and the tubes' median
    width over the steps."""
    fig, (ax, aw) = plt.subplots(1, 2, figsize=(12, 5), constrained_layout=True)
    draw_regions(ax, problem, point, dims)
    centre = ((cert.lower + cert.upper) / 2).numpy()
    reached = cert.entry <= cert.steps
    levels = [
        ("RAS, no horizon", cert.forever, "tab:blue"),
        (f"RAS over {cert.steps} steps", cert.horizon & ~cert.forever, "tab:cyan"),
        ("reaches T safely", reached & ~cert.horizon, "tab:orange"),
        ("not certified", ~reached & ~cert.horizon, "tab:red"),
    ]
    for label, mask, color in levels:
        ax.scatter(centre[mask.numpy(), dims[0]], centre[mask.numpy(), dims[1]], s=12, color=color,
                   label=f"{label} ({int(mask.sum())})")  # fmt: skip
    ax.legend(loc="lower left", fontsize=8)
    ax.set_title(f"{problem.name}: start boxes (centres; other coordinates vary)")
    for j, name in enumerate(problem.state_names):
        aw.plot(cert.width[:, j].numpy(), label=name if j < 10 else None)
    aw.set_yscale("log")
    aw.set_xlabel("step")
    aw.set_ylabel("median width of the tubes' boxes")
    aw.legend(fontsize=7, ncol=2)
    fig.savefig(path, dpi=120)
    plt.close(fig)
