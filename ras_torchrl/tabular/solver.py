"""Value iteration on a grid for H, H_g, V and V_RA (PROBLEMS.md, paper Sec. IV).

Membership threshold (one, used everywhere): ``AS = {H_margin > 0}``, the margin form of stage
H (see ``bellman``), which is ``{H >= 0}`` up to the nodes where ``H_margin`` is exactly 0 (the
kernel's boundary, e.g. ``|x1| = 1`` where ``g = 0``). No ``eps > 0`` is used: outside AS, ``H``
is ``gamma**t`` times the margin at the forced exit and can be arbitrarily close to 0, so any
``H >= -eps`` would admit states that do leave. ``H_g = g`` on AS and ``H`` elsewhere, so
``H_g > 0 <=> AS``. ``RAS = {V > 0}``, ``RA = {V_RA > 0}``.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import logging
import time
from pathlib import Path

import torch

from ..checkpoint import atomic_write, plain_data
from ..progress import bar as progress_bar
from ..reachability import scale_reach
from .actions import action_set
from .bellman import GridGame, TargetRule, backup, make_game
from .grid import Grid, make_grid

log = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True)
class Convergence:
    iterations: int
    residual: float  # max |W_k - W_{k-1}| at the last iteration
    converged: bool
    seconds: float


def value_iteration(
    game: GridGame,
    rule: TargetRule,
    tolerance: float,
    max_iterations: int,
    progress: bool = False,
    set_patience: int = 0,
) -> tuple[torch.Tensor, Convergence]:
    """Iterate ``rule``'s backup from its start until ``max |W_k - W_{k-1}| <= tolerance`` and
    no node's sign has changed for ``set_patience`` iterations: a reach after ``t`` steps is worth
    ``gamma^t g``, which falls below any tolerance while the set ``{W > 0}`` still grows."""
    if tolerance <= 0 or max_iterations < 1 or set_patience < 0:
        raise ValueError(
            "need tolerance > 0, max_iterations >= 1 and set_patience >= 0, got "
            f"{tolerance}, {max_iterations}, {set_patience}"
        )
    start = time.perf_counter()
    cap_next = game.successor_cap(rule.cap_fn)
    values = rule.initial()
    residual, settled = float("inf"), 0  # settled: iterations in a row without a sign change
    bar = progress_bar(
        progress, iterable=range(1, max_iterations + 1), desc=f"value iteration {rule.name}", leave=False
    )
    for k in bar:
        new = backup(game, rule, values, cap_next)
        residual = float((new - values).abs().max())
        settled = settled + 1 if torch.equal(new > 0, values > 0) else 0
        values = new
        if k % 10 == 0:
            bar.set_postfix(residual=f"{residual:.1e}")
        if residual <= tolerance and settled >= set_patience:
            break
    bar.close()
    converged = residual <= tolerance and settled >= set_patience
    return values, Convergence(k, residual, converged, time.perf_counter() - start)


@dataclasses.dataclass(frozen=True)
class TabularSolution:
    """Value grids, sets and solver statistics of one problem; policies live in ``policies``."""

    problem: object
    grid: Grid
    controls: torch.Tensor  # (num_u, control_dim)
    disturbances: torch.Tensor  # (num_d, disturbance_dim)
    gamma: float
    H_margin: torch.Tensor
    H: torch.Tensor
    H_g: torch.Tensor
    V: torch.Tensor
    V_RA: torch.Tensor | None
    convergence: dict[str, Convergence]
    setup_seconds: float

    @property
    def kernel(self) -> torch.Tensor:
        """AS = {H_margin > 0} at the nodes (the robust viability kernel in T and C)."""
        return self.H_margin > 0

    @property
    def ras_set(self) -> torch.Tensor:
        return self.V > 0

    @property
    def ra_set(self) -> torch.Tensor:
        if self.V_RA is None:
            raise ValueError("this solution was computed without the RA baseline (with_ra=False)")
        return self.V_RA > 0

    @property
    def solve_seconds(self) -> float:
        return self.setup_seconds + sum(c.seconds for c in self.convergence.values())

    def volumes(self) -> dict[str, float]:
        nodes = self.grid.points()
        g = self.problem.target_margin(nodes)
        out = {
            "as_volume": self.grid.volume(self.kernel),
            "ras_volume": self.grid.volume(self.ras_set),
            "target_volume": self.grid.volume(g > 0),
            "safe_volume": self.grid.volume(self.problem.safety_margin(nodes) > 0),
        }
        if self.V_RA is not None:
            out["ra_volume"] = self.grid.volume(self.ra_set)
        return out


def solve(
    problem,
    resolution=401,
    control_points=13,
    disturbance_points=5,
    gamma: float = 0.95,
    tolerance: float = 1e-5,
    max_iterations: int = 2000,
    set_patience: int = 0,
    with_ra: bool = True,
    reach_scale: float = 1.0,
    device="cpu",
    dtype=torch.float32,
    progress: bool = False,
) -> TabularSolution:
    """Solve stage H, then H_g, stage V and (``with_ra``) the RA baseline on a grid.

    ``control_points`` / ``disturbance_points``: values per action dimension, box corners included.
    ``set_patience``: iterations without a sign change that convergence also needs
    (:func:`value_iteration`).
    ``reach_scale``: factor on the positive part of V's and V_RA's reach terms (``scale_reach``;
    the sets do not depend on it, the values above 0 do).
    """
    if not 0 < gamma < 1:
        raise ValueError(f"gamma must be in (0, 1), got {gamma}")
    start = time.perf_counter()
    grid = make_grid(problem, resolution, dtype=dtype, device=device)
    controls = action_set(problem, "control", control_points, dtype, device)
    disturbances = action_set(problem, "disturbance", disturbance_points, dtype, device)
    log.info(
        "grid solver: %s nodes (periodic: %s), %d controls x %d disturbances",
        "x".join(map(str, grid.shape)),
        [problem.state_names[i] for i, p in enumerate(grid.periodic) if p] or "none",
        len(controls),
        len(disturbances),
    )
    game = make_game(problem, grid, controls, disturbances)
    nodes = grid.points()
    g, l = problem.target_margin(nodes), problem.safety_margin(nodes)
    setup = time.perf_counter() - start

    def rule(name, cap, cap_fn, floor, margin_form=False):
        return TargetRule(
            name, cap, cap_fn, floor, gamma, "positive" if margin_form else None, start_from_above=margin_form
        )

    conv = {}
    h_margin, conv["H"] = value_iteration(
        game,
        rule("H", torch.minimum(g, l), problem.gbar, None, True),
        tolerance,
        max_iterations,
        progress,
        set_patience,
    )
    H = torch.clamp(h_margin, max=0)
    H_g = torch.where(h_margin > 0, g, H)
    V, conv["V"] = value_iteration(
        game,
        rule("V", l, problem.safety_margin, scale_reach(H_g, reach_scale)),
        tolerance,
        max_iterations,
        progress,
        set_patience,
    )
    V_RA = None
    if with_ra:
        V_RA, conv["RA"] = value_iteration(
            game,
            rule("RA", l, problem.safety_margin, scale_reach(g, reach_scale)),
            tolerance,
            max_iterations,
            progress,
            set_patience,
        )
    return TabularSolution(
        problem, grid, controls, disturbances, gamma, h_margin, H, H_g, V, V_RA, conv, setup
    )


#: the keys of ``three_d`` in ``conf/algo/tabular.yaml``: they replace the top-level ones in 3-D
THREE_D_KEYS = ("resolution", "control_points", "disturbance_points")


def solve_from_config(problem, cfg, cache: str | Path | None = None, **overrides) -> TabularSolution:
    """``solve`` with the keys of ``conf/algo/tabular.yaml`` (``overrides`` take precedence, e.g.
    ``progress``, the ``progress_bar`` setting); a 3-D
    problem takes ``resolution``, ``control_points`` and ``disturbance_points`` from ``three_d``.

    ``cache``: a file that keeps the solution (:func:`save_solution`); a later call with the same
    problem (name, constants and dynamics) and settings loads it instead of solving again."""
    keys = (
        "resolution",
        "control_points",
        "disturbance_points",
        "gamma",
        "tolerance",
        "max_iterations",
        "set_patience",
        "device",
    )
    settings = {k: cfg[k] for k in keys}
    three_d = cfg.get("three_d") if problem.state_dim == 3 else None
    if three_d:
        unknown = sorted(set(three_d) - set(THREE_D_KEYS))
        if unknown:
            raise ValueError(f"unknown key(s) {unknown} in three_d; valid: {', '.join(THREE_D_KEYS)}")
        settings.update({k: three_d[k] for k in three_d if three_d[k] is not None})
    settings.update(overrides)
    if cache is not None and (solution := load_solution(cache, problem, settings)) is not None:
        return solution
    solution = solve(problem, **settings)
    if cache is not None:
        try:
            save_solution(cache, solution, settings)
        except OSError as exc:  # a read-only or full disk loses the cache, not the solution
            log.warning(
                "cannot save the grid solution to %s (%s): it will be solved again next time", cache, exc
            )
    return solution


# ----------------------------------------------------------------- the cached solution
#: the layout of a saved solution; a file of another layout is solved again
CACHE_FORMAT = 1
_VALUES = ("H_margin", "H", "H_g", "V", "V_RA")


def problem_fingerprint(problem) -> torch.Tensor:
    """The problem's ``f``, ``g`` and ``l`` at 64 fixed states and actions: a saved solution is
    only reused for the same dynamics and margins, not only the same name and constants (a user's
    problem class may change between runs)."""
    gen = torch.Generator().manual_seed(0)
    x = problem.sample(64, generator=gen)

    def action(low, high):
        return low + (high - low) * torch.rand(64, low.numel(), generator=gen)

    u, d = (
        action(problem.control_low, problem.control_high),
        action(problem.disturbance_low, problem.disturbance_high),
    )
    columns = (problem.step(x, u, d), problem.target_margin(x), problem.safety_margin(x), problem.gbar(x))
    return torch.cat([c.reshape(64, -1) for c in columns], dim=1).double()


@functools.cache
def solver_source_hash() -> str:
    """A hash of the solver's sources (this package and the reach rule it shares with the
    learner): a solution saved by other solver code is solved again."""
    digest = hashlib.sha256()
    here = Path(__file__).parent
    for path in [*sorted(here.glob("*.py")), here.parent / "reachability.py"]:
        digest.update(path.read_bytes())
    return digest.hexdigest()


def _key(problem, settings: dict) -> dict:
    """What a saved solution must match: the problem's constants, the solver's settings (not
    ``progress``, which changes nothing in the result; ``device`` as torch names it, so ``"cpu"``
    and ``torch.device("cpu")`` match) and the solver's code."""
    settings = {k: v for k, v in settings.items() if k != "progress"}
    if settings.get("device") is not None:
        settings["device"] = str(torch.device(settings["device"]))
    return plain_data({"problem": problem.describe(), "settings": settings, "solver": solver_source_hash()})


def save_solution(path: str | Path, solution: TabularSolution, settings: dict) -> None:
    """Write ``solution`` (solved with ``settings``) to ``path`` atomically."""
    payload = {
        "format": CACHE_FORMAT,
        "key": _key(solution.problem, settings),
        "fingerprint": problem_fingerprint(solution.problem),
        "values": {k: getattr(solution, k) for k in _VALUES if getattr(solution, k) is not None},
        "controls": solution.controls,
        "disturbances": solution.disturbances,
        "gamma": solution.gamma,
        "convergence": {k: dataclasses.asdict(c) for k, c in solution.convergence.items()},
        "setup_seconds": solution.setup_seconds,
    }
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, lambda f: torch.save(payload, f))


def load_solution(path: str | Path, problem, settings: dict) -> TabularSolution | None:
    """The solution saved at ``path`` if it was solved for ``problem`` with ``settings``, else
    ``None`` (no file, another problem or settings, or an unreadable file: a warning)."""
    path = Path(path)
    if not path.is_file():
        return None
    try:
        saved = torch.load(path, map_location="cpu", weights_only=True)
        matches = saved["format"] == CACHE_FORMAT and saved["key"] == _key(problem, settings)
        if matches:
            fingerprint = problem_fingerprint(problem)
            matches = saved["fingerprint"].shape == fingerprint.shape and torch.allclose(
                saved["fingerprint"], fingerprint, rtol=0, atol=1e-9, equal_nan=True
            )
    except Exception as exc:  # a truncated or foreign file: solve again, and say so
        log.warning("cannot read the saved grid solution %s (%s): solving again", path, exc)
        return None
    if not matches:
        log.info("the grid solution saved at %s is for another problem or settings: solving again", path)
        return None
    device = settings.get("device", "cpu")
    values = {k: saved["values"].get(k) for k in _VALUES}
    values = {k: None if v is None else v.to(device) for k, v in values.items()}
    grid = make_grid(problem, settings["resolution"], dtype=values["V"].dtype, device=device)
    convergence = {k: Convergence(**c) for k, c in saved["convergence"].items()}
    log.info("grid solution loaded from %s (solved there in %.1f s)", path, saved["setup_seconds"]
             + sum(c.seconds for c in convergence.values()))  # fmt: skip
    return TabularSolution(
        problem,
        grid,
        saved["controls"].to(device),
        saved["disturbances"].to(device),
        saved["gamma"],
        convergence=convergence,
        setup_seconds=saved["setup_seconds"],
        **values,
    )
