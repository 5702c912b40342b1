"""A sound certificate for part of a learned RAS set: a chain of grid cells (``stage=certify``).

The sampling box is cut into a grid of cells. For every cell ``c``, :mod:`.bounds` gives a box
``F(c)`` that contains ``f(x, pi_RAS(x), d)`` for every state ``x`` in ``c`` and every ``d`` in the
disturbance box, through the problem's own ``step`` and the shipped switching policy (where the
switch is not decided over a cell, both of its branches are bounded), and boxes containing
``g`` and ``l`` over ``c``. Then, with ``cells(F(c))`` the cells that ``F(c)`` meets (none if it
leaves the grid):

- **stay**: ``S_0`` = the cells inside ``T ∩ C`` (``g > 0`` and ``l > 0`` on the whole cell);
  ``S_{j+1} = {c in S_j : cells(F(c)) ⊆ S_j}``, down to its fixed point ``S*``. From a state in
  ``S*`` the next state is in ``S*`` whatever the disturbance, so every trajectory from ``S*`` stays
  in ``T ∩ C`` forever: the RAS task, done at once.
- **reach**: ``R_0 = S*``; ``R_{k+1} = R_k ∪ {c : l > 0 on c, cells(F(c)) ⊆ R_k}``, up to its fixed
  point ``R*``. By induction on ``k``, every trajectory from a state in ``R_k`` stays in ``C`` and is
  in ``S*`` after at most ``k`` steps, then stays there: the RAS task, for every disturbance
  sequence. ``R*`` is the certified set, and the number of rounds is the step bound.

Both are greatest / least fixed points over finitely many cells, so they end. The certificate is
about the discrete-time model as the environment steps it (the actions clipped to their boxes)
and the networks evaluated in float64, their actions widened by ``action_margin`` of each box's
half-width to cover their float32 evaluation too. It is sound wherever :mod:`.bounds` is; what it
cannot decide (the bounds are first order, the cells finite) stays undecided, never certified.
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
import math
import time
from collections.abc import Callable

import torch

from envs import Problem

from ..progress import bar as progress_bar
from .bounds import Box, UnboundedOperation

log = logging.getLogger(__name__)


#: the most cells a split grid may have (its bounds take about 100 bytes a cell per dimension)
MAX_CELLS = 2**24


@dataclasses.dataclass
class CellGrid:
    """``shape`` cells (per state dimension) over the box ``[low, high]``; ``periodic``: the angle
    dimensions (a box there is inside the grid whatever its ends, after ``wrap_angle``)."""

    low: torch.Tensor
    high: torch.Tensor
    shape: tuple[int, ...]
    periodic: tuple[int, ...] = ()

    @classmethod
    def over(cls, problem: Problem, cells: int) -> CellGrid:
        """About ``cells`` cells over the sampling box, as many along every dimension."""
        per = max(2, int(round(cells ** (1 / problem.state_dim))))
        low, high = problem.sample_low.double(), problem.sample_high.double()
        return cls(low, high, (per,) * problem.state_dim, tuple(problem.angle_dims))

    @property
    def width(self) -> torch.Tensor:
        return (self.high - self.low) / torch.tensor(self.shape, dtype=torch.float64)

    @property
    def size(self) -> int:
        return math.prod(self.shape)

    @property
    def cell_volume(self) -> float:
        return float(self.width.prod())

    def corners(self, flat: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(lower, upper)`` corners ``[N, n]`` of the cells with flat indices ``flat``."""
        idx = torch.stack(torch.unravel_index(flat, self.shape), dim=-1).double()
        lower = self.low + idx * self.width
        return lower, torch.minimum(lower + self.width, self.high)

    def cell_of(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The flat index of the cell holding each state of ``x [..., n]``, and whether it is on the
        grid at all (off it, the index is that of the nearest cell)."""
        idx = ((x.double() - self.low) / self.width).floor().long()
        top = torch.tensor(self.shape)
        on = ((idx >= 0) & (idx < top)).all(-1)
        return _flat_index(torch.minimum(idx.clamp(min=0), top - 1), self.shape), on

    def index_range(
        self, lo: torch.Tensor, hi: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The cell-index range ``[first, last]`` per dimension that a box ``[lo, hi]`` meets, and
        whether the box lies inside the grid at all."""
        ends_inside = (lo >= self.low) & (hi <= self.high)
        ends_inside[..., list(self.periodic)] = True
        inside = ends_inside.all(-1)
        top = torch.tensor(self.shape) - 1
        first = torch.minimum(((lo - self.low) / self.width).floor().clamp(min=0).long(), top)
        last = torch.minimum(((hi - self.low) / self.width).floor().clamp(min=0).long(), top)
        return first, last, inside & torch.isfinite(lo).all(-1) & torch.isfinite(hi).all(-1)


def count_inside(member: torch.Tensor, first: torch.Tensor, last: torch.Tensor) -> torch.Tensor:
    """How many cells of each index range ``[first, last]`` (``[N, n]``) are in ``member`` (a
    boolean array of the grid's shape): one n-D summed-area table, ``2^n`` lookups per range."""
    n = member.ndim
    table = member.long()
    for d in range(n):
        table = table.cumsum(d)
    table = torch.nn.functional.pad(table, [1, 0] * n)  # table[i + 1] = count of cells <= i
    total = torch.zeros(len(first), dtype=torch.long)
    for corner in itertools.product((0, 1), repeat=n):
        idx = [last[:, d] + 1 if c else first[:, d] for d, c in enumerate(corner)]
        sign = (-1) ** (n - sum(corner))
        total += sign * table[tuple(idx)]
    return total


def all_inside(member: torch.Tensor, first: torch.Tensor, last: torch.Tensor) -> torch.Tensor:
    """Whether every cell of each index range ``[first, last]`` is in ``member``."""
    return count_inside(member, first, last) == (last - first + 1).prod(-1)


@dataclasses.dataclass
class CellBounds:
    """What :func:`cell_bounds` knows of every cell: its image's index range, whether the image
    is inside the grid, and whether the cell lies in ``T ∩ C`` / in ``C`` as a whole."""

    first: torch.Tensor
    last: torch.Tensor
    image_inside: torch.Tensor
    in_target_and_safe: torch.Tensor
    safe: torch.Tensor
    bounded: int  #: the cells bounded (all, unless the time ran out)

    def children(self, grid: CellGrid, factor: int = 2) -> CellBounds:
        """The same bounds for the cells of ``grid`` split ``factor`` times along every dimension,
        each child with its parent's (they hold for every part of a cell): row-major over the fine grid."""
        parent = _to_children(torch.arange(grid.size), grid, factor)
        return CellBounds(
            self.first[parent] * factor,
            self.last[parent] * factor + factor - 1,
            self.image_inside[parent],
            self.in_target_and_safe[parent],
            self.safe[parent],
            self.bounded,
        )

    def update(self, cells: torch.Tensor, own: CellBounds) -> None:
        """Replace the bounds of ``cells`` (flat indices) by their ``own`` (tighter) ones."""
        for name in ("first", "last", "image_inside", "in_target_and_safe", "safe"):
            getattr(self, name)[cells] = getattr(own, name)
        self.bounded += own.bounded


def _widened(u: Box, margin: torch.Tensor, x: Box) -> Box:
    """The actions ``u`` with ``margin`` more radius (the float32 networks' actions too), keeping
    their affine form in ``x``'s generators where they have one."""
    if u.aff is None:
        c, r = (u.lo + u.hi) / 2, (u.hi - u.lo) / 2
        G = torch.zeros(*c.shape, x.aff[1].shape[-1], dtype=torch.float64)
    else:
        c, G, r = u.aff
    return Box.affine(c, G, r + margin)


def cell_bounds(
    problem: Problem,
    policy: Callable,
    grid: CellGrid,
    cells: torch.Tensor | None = None,
    action_margin: float = 1e-5,
    chunk: int = 16384,
    progress=False,
    deadline: float | None = None,
) -> CellBounds:
    """:class:`CellBounds` of the ``cells`` (flat indices; all by default) of ``grid`` under ``policy``
    (a torch function of the state, evaluated on :class:`~.bounds.Box` inputs) and the whole
    disturbance box. Past ``deadline`` (a ``time.monotonic()`` value) the cells left unbounded can
    be in no set."""
    cells = torch.arange(grid.size) if cells is None else cells
    d_low, d_high = problem.disturbance_low.double(), problem.disturbance_high.double()
    half = (problem.control_high - problem.control_low).double() / 2
    parts, bounded = [], 0
    bar = progress_bar(progress, total=len(cells), desc="certify: bounds per cell", leave=False)
    with torch.no_grad():
        for flat in cells.split(chunk):
            if deadline is not None and time.monotonic() > deadline:
                log.warning(
                    "certify: out of time after %d of %d cells; the rest stay undecided", bounded, len(cells)
                )
                none = torch.zeros(len(flat), dtype=torch.bool)
                zero = torch.zeros(len(flat), grid.low.numel(), dtype=torch.long)
                parts.append((zero, zero, none, none, none))
                continue
            lower, upper = grid.corners(flat)
            n = len(flat)
            x, d = Box.inputs((lower, upper), (d_low.expand(n, -1), d_high.expand(n, -1)))
            try:
                u = policy(x)
                nxt = problem.step(x, _widened(u, half * action_margin, x), d)
                g, l = problem.target_margin(x), problem.safety_margin(x)
            except UnboundedOperation as exc:
                raise UnboundedOperation(f"{type(problem).__name__} cannot be certified: {exc}") from None
            first, last, inside = grid.index_range(nxt.lo, nxt.hi)
            parts.append((first, last, inside, (g.lo > 0) & (l.lo > 0), l.lo > 0))
            bounded += len(flat)
            bar.update(len(flat))
    bar.close()
    return CellBounds(*(torch.cat(p) for p in zip(*parts)), bounded=bounded)


def greatest_invariant(grid: CellGrid, b: CellBounds) -> tuple[torch.Tensor, int]:
    """``S*``: the cells of ``T ∩ C`` whose image stays in the set, by elimination; and the rounds."""
    member = b.in_target_and_safe.clone()
    rounds = 0
    while True:
        keep = member & b.image_inside & all_inside(member.view(grid.shape), b.first, b.last)
        rounds += 1
        if torch.equal(keep, member):
            return member, rounds
        member = keep


def least_reach(
    grid: CellGrid, b: CellBounds, stay: torch.Tensor, max_rounds: int
) -> tuple[torch.Tensor, int]:
    """``R*``: ``S*`` and, round after round, the safe cells whose image lies in the set so far;
    and the rounds that added cells (the step bound)."""
    member = stay.clone()
    for rounds in range(max_rounds):
        new = ~member & b.safe & b.image_inside & all_inside(member.view(grid.shape), b.first, b.last)
        if not new.any():
            return member, rounds
        member |= new
    log.warning("certify: reach rounds capped at %d; the certified set may grow with more", max_rounds)
    return member, max_rounds


@dataclasses.dataclass
class Certificate:
    """The certified cells of a grid: ``stay`` (``S*``) and ``certified`` (``R*``, ``S*`` included),
    flat over ``grid``; ``steps``: every certified start is in ``S*`` within this many steps."""

    grid: CellGrid
    stay: torch.Tensor
    certified: torch.Tensor
    steps: int
    seconds: float
    bounded: int  #: the cells bounded (``certify.minutes`` may stop it first)

    def contains(self, x: torch.Tensor) -> torch.Tensor:
        """Whether each state of ``x [..., n]`` lies in a certified cell (``False`` off the grid)."""
        flat, on = self.grid.cell_of(x)
        return on & self.certified[flat]


def certify(
    problem: Problem,
    policy: Callable,
    cells: int = 2**20,
    max_rounds: int = 10_000,
    progress=False,
    minutes: float | None = None,
    splits: int = 0,
    **kw,
) -> Certificate:
    """The :class:`Certificate` of ``policy`` (``pi_RAS``) on about ``cells`` grid cells; with
    ``minutes``, the cells not bounded by then stay undecided.

    ``splits``: then, that many times, the grid is halved along every dimension; each child cell
    keeps its parent's bounds (they hold on every part of a cell), except the children of the
    frontier, which get their own: the cells not yet certified whose image meets the certified set,
    and those of ``T ∩ C`` outside the invariant set. Both fixed points run again on the finer grid.
    """
    start = time.perf_counter()
    deadline = None if minutes is None else time.monotonic() + 60 * minutes
    grid = CellGrid.over(problem, cells)
    bounds = cell_bounds(problem, policy, grid, progress=progress, deadline=deadline, **kw)
    stay, certified, steps = _fixed_points(grid, bounds, max_rounds)
    for _ in range(splits):
        if grid.size * 2 ** len(grid.shape) > MAX_CELLS:
            log.warning("certify: no more splits, a finer grid would exceed %d cells", MAX_CELLS)
            break
        coarse, grid = grid, dataclasses.replace(grid, shape=tuple(2 * n for n in grid.shape))
        frontier = _frontier(coarse, bounds, stay, certified)
        bounds, own = bounds.children(coarse), torch.zeros(grid.size, dtype=torch.bool)
        stay, certified = (_to_children(m, coarse) for m in (stay, certified))
        while True:  # split the frontier, again as the certified set grows
            kids = (_to_children(frontier, coarse) & ~own).nonzero().squeeze(1)
            if not len(kids):
                break
            log.info("certify: %d cells of a %s grid bounded on their own", len(kids), grid.shape)
            bounds.update(
                kids, cell_bounds(problem, policy, grid, kids, progress=progress, deadline=deadline, **kw)
            )
            own[kids] = True
            stay, certified, steps = _fixed_points(grid, bounds, max_rounds)
            frontier = _parents_mask(_frontier(grid, bounds, stay, certified), coarse)
    return Certificate(grid, stay, certified, steps, time.perf_counter() - start, bounds.bounded)


def _fixed_points(grid: CellGrid, bounds: CellBounds, max_rounds: int) -> tuple:
    """``(S*, R*, the step bound)`` of ``bounds`` on ``grid``."""
    stay, _ = greatest_invariant(grid, bounds)
    certified, steps = least_reach(grid, bounds, stay, max_rounds)
    return stay, certified, steps


def _frontier(
    grid: CellGrid, bounds: CellBounds, stay: torch.Tensor, certified: torch.Tensor
) -> torch.Tensor:
    """The cells worth bounding more finely: not certified, and either their image meets the
    certified set or they lie in ``T ∩ C`` outside the invariant set."""
    meets = count_inside(certified.view(grid.shape), bounds.first, bounds.last) > 0
    return ~certified & (meets | (bounds.in_target_and_safe & ~stay))


def _to_children(values: torch.Tensor, grid: CellGrid, factor: int = 2) -> torch.Tensor:
    """Per-cell ``values`` of ``grid`` (flat) on the grid split ``factor`` times per dimension, each
    child with its parent's value (row-major)."""
    v = values.view(grid.shape)
    for d in range(v.ndim):
        v = v.repeat_interleave(factor, dim=d)
    return v.reshape(-1)


def _parents_mask(mask: torch.Tensor, grid: CellGrid, factor: int = 2) -> torch.Tensor:
    """The cells of ``grid`` with a child in ``mask`` (a mask of the grid split ``factor`` times)."""
    m = mask.view(tuple(s * factor for s in grid.shape)).float()
    m = m.reshape(*[v for s in grid.shape for v in (s, factor)])
    return m.amax(dim=tuple(range(1, 2 * len(grid.shape), 2))).reshape(-1) > 0


class SoundnessError(RuntimeError):
    """A certified cell holds a start that a rollout falsified: a bug in the bounds, never a result."""


#: the cell statuses of ``boxes.npz``
CERTIFIED, UNDECIDED, FALSIFIED = 1, 0, -1


def summarize(
    cert: Certificate, learned: Callable, samples: torch.Tensor, failures: torch.Tensor | None
) -> tuple:
    """``(summary, lower, upper, status)``: the figures of ``certificate.json`` and the cells of
    ``boxes.npz`` (certified; undecided: not certified, centre in the learned set ``learned``;
    falsified: holding a start of ``failures``, the run's counterexamples).

    ``certified_fraction``: the share of the ``samples`` (uniform states) in the learned set that
    lie in certified cells. Raises :class:`SoundnessError` if a certified cell holds a failure."""
    g = cert.grid
    flat = torch.arange(g.size)
    lower, upper = g.corners(flat)
    status = torch.full((g.size,), UNDECIDED - 2, dtype=torch.int8)  # -2: outside the learned set
    centre_in = torch.cat([learned((lo + hi) / 2) for lo, hi in zip(lower.split(65536), upper.split(65536))])
    status[centre_in] = UNDECIDED
    status[cert.certified] = CERTIFIED
    if failures is not None and len(failures):
        hit = failures.double()
        bad = cert.contains(hit)
        if bad.any():
            raise SoundnessError(
                f"{int(bad.sum())} counterexample starts lie in certified cells, e.g. "
                f"{hit[bad][0].tolist()}: the bounds are unsound somewhere (please report it)"
            )
        flat, on = g.cell_of(hit)
        status[flat[on]] = FALSIFIED
    inside = learned(samples)
    cells = status >= FALSIFIED
    summary = {
        "certified_fraction": float(cert.contains(samples[inside]).float().mean()) if inside.any() else 0.0,
        "certified_volume": int((status == CERTIFIED).sum()) * g.cell_volume,
        "stay_volume": int(cert.stay.sum()) * g.cell_volume,
        "undecided_volume": int((status == UNDECIDED).sum()) * g.cell_volume,
        "falsified_volume": int((status == FALSIFIED).sum()) * g.cell_volume,
        "learned_volume": float(inside.float().mean()) * float((g.high - g.low).prod()),
        "step_bound": cert.steps,
        "cells": g.size,
        "cells_bounded": cert.bounded,
        "cells_per_dim": list(g.shape),
        "boxes": int(cells.sum()),
        "seconds": cert.seconds,
    }
    return summary, lower[cells], upper[cells], status[cells]


def _flat_index(idx: torch.Tensor, shape) -> torch.Tensor:
    """Row-major flat indices of cell indices ``idx [..., n]``."""
    flat = torch.zeros(idx.shape[:-1], dtype=torch.long)
    for d, n in enumerate(shape):
        flat = flat * n + idx[..., d]
    return flat
