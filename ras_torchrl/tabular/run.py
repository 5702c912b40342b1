"""``algo=tabular``: solve a 2-D or 3-D problem on a grid, write metrics, value grids and figures.

Called by the Hydra entry point as ``run(problem, cfg.algo, run_dir, cfg.env.slice)``; the keys of
``cfg`` are documented in ``conf/algo/tabular.yaml``.
"""

from __future__ import annotations

import logging
import pathlib

import numpy as np
import torch

from ..checkpoint import write_json
from ..rollout import ras_task_success, rollout
from . import figures, policies
from .solver import solve_from_config

log = logging.getLogger(__name__)


def _trajectory(solution, start, steps):
    """A switching-policy rollout against the worst-case disturbance from ``start`` (or, if that is
    outside RAS, from the RAS node nearest to it), and the step at which pi_H takes over."""
    x0 = torch.tensor([start], dtype=solution.grid.axes[0].dtype, device=solution.grid.axes[0].device)
    if not bool(policies.value_at(solution, "V", x0)[0] > 0):
        nodes = solution.grid.points()[solution.ras_set]
        x0 = nodes[(nodes - x0).norm(dim=-1).argmin()][None]
    pi = policies.GridSwitchingPolicy(solution)
    states = rollout(solution.problem, x0, pi.control, pi.disturbance, steps)
    stay = (policies.h_g(solution, states[:, 0]) > 0).nonzero()
    success = bool(ras_task_success(solution.problem, states)[0])
    return states[:, 0], (int(stay[0]) if len(stay) else None), success


def run(problem, cfg, run_dir: pathlib.Path, plane=None, progress="auto") -> dict:
    """Solve ``problem`` (2-D or 3-D) with the tabular solver; write ``metrics.json``, ``values.npz``
    and PNGs. ``plane`` is ``env.slice`` (``dims`` and ``point``; null point: the sampling box's
    centre): the figures of a 3-D problem show that plane through the nearest grid nodes."""
    run_dir = pathlib.Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    dims = tuple(plane["dims"]) if plane is not None else (0, 1)
    point = None if plane is None or plane.get("point") is None else [float(v) for v in plane["point"]]
    start = cfg.get("trajectory_start")
    if start is None:  # the slice point, else the sampling box's centre
        start = point if point is not None else [(lo + hi) / 2 for lo, hi in zip(*problem.sample_bounds)]
    if len(start) != problem.state_dim:
        raise ValueError(
            f"algo.trajectory_start needs {problem.state_dim} numbers for {problem.name}, got {list(start)}"
        )
    solution = solve_from_config(problem, cfg, progress=progress)
    section = figures.make_plane(solution, dims, point)
    metrics = {
        **solution.volumes(),
        "solve_seconds": solution.solve_seconds,
        "iterations": {k: c.iterations for k, c in solution.convergence.items()},
        "converged": {k: c.converged for k, c in solution.convergence.items()},
        "resolution": list(solution.grid.shape),
        "num_controls": len(solution.controls),
        "num_disturbances": len(solution.disturbances),
        "gamma": solution.gamma,
        "membership": "AS = {H_margin > 0}, RAS = {V > 0}, RA = {V_RA > 0}",
    }
    clbf_mask = None
    if cfg.clbf and problem.name == "double_integrator":
        from .clbf import clbf_baseline
        from .polygon import reach_avoid_stay_set, viability_kernel

        kernel = viability_kernel(problem)
        ras = reach_avoid_stay_set(problem, kernel.polygon)
        metrics.update(oracle_as_volume=kernel.area, oracle_ras_volume=ras.area)
        try:
            clbf = clbf_baseline(problem)
        except ValueError as err:  # e.g. constants for which no LQR design certifies: the set is empty
            log.warning("CLBF baseline: %s; its set is empty (clbf_volume 0)", err)
            metrics.update(clbf_volume=0.0, clbf_lqr_weights=None)
        else:
            clbf_mask = torch.from_numpy(clbf.contains(solution.grid.points().cpu().double().numpy()))
            metrics.update(
                clbf_volume=clbf.volume,
                clbf_lqr_weights={"q2": clbf.q2, "r": clbf.r},
                clbf_inside_ras=bool((~clbf_mask | solution.ras_set.cpu()).all()),
            )
    if bool(solution.ras_set.any()):
        states, switch, success = _trajectory(solution, [float(v) for v in start], cfg.trajectory_steps)
        metrics["trajectory"] = {
            "start": states[0].tolist(),
            "switch_step": switch,
            "ras_task_success": success,
        }
    else:
        states = switch = None
        metrics["trajectory"] = None
    if section.fixed:
        metrics["figure_slice"] = {
            "dims": list(section.dims),
            "point": {
                problem.state_names[i]: float(solution.grid.axes[i][k]) for i, k in section.fixed.items()
            },
        }
    figures.value_heatmaps(solution, run_dir / "values_H_Hg.png", section)
    figures.ras_set_figure(solution, run_dir / "ras_set.png", clbf_mask, states, switch, section)
    figures.ra_vs_ras_figure(solution, run_dir / "ra_vs_ras.png", section)
    grids = {
        "H": solution.H,
        "H_g": solution.H_g,
        "V": solution.V,
        "V_RA": solution.V_RA,
        "H_margin": solution.H_margin,
    }
    np.savez_compressed(
        run_dir / "values.npz",
        **{f"axis_{i}": a.cpu().numpy() for i, a in enumerate(solution.grid.axes)},
        **{k: v.cpu().numpy() for k, v in grids.items()},
    )
    write_json(run_dir / "metrics.json", metrics)
    return metrics
