"""Exact bounds on the VTOL's stage-H kernel (issue 9, point 4), without any learning.

The stage-H kernel is the set of states from which the ego can stay in ``T ∩ C`` forever against
every wind sequence. Two facts make it computable:

1. **The other VTOLs and the building (almost) never matter inside T.** The other VTOLs follow a
   deterministic, per-axis clipped PD law to their way points, so from each sampled state their
   whole future is known. A collision with an ego inside the open ball ``T`` (radius ``rbar``
   around ``pbar``) is possible only where another VTOL comes within ``rbar + 2 r_d`` of
   ``pbar`` at some step (and there it is, up to a few mm: the ego can hold itself in a box of
   half-width 0.005 around any point of the ball, :class:`AxisKernels`).
   :func:`other_vtols_min_distance` simulates that future and bounds its infinite tail exactly
   (:func:`pd_tail_bound`). The building and the domain box are fixed and clear the ball by a
   margin (:func:`static_clearances`).
2. **Without them the game decouples per axis.** Each axis is a double integrator with its own
   control and disturbance component, ``p' = p + dt v``, ``v' = clip(v + dt (u + d), -vmax, vmax)``,
   ``d in [-d_max, d_max]`` on x and y and ``d = 0`` on z. Its robust kernel of an interval
   ``[-a, a]`` is a convex polygon, computed exactly by :func:`polygon.robust_kernel` (the
   velocity clip is inactive there: :func:`clip_inactive_margin`).

Bounds on the kernel ``K`` of ``T ∩ C`` (the ego's position relative to ``pbar``):

- **outer**: ``K ⊆ T ∩ {every axis in the kernel of [-rbar, rbar]}`` (staying in the ball keeps
  every axis in ``[-rbar, rbar]``; the per-axis game's kernel does not depend on the other axes);
- **inner**: for half-widths ``a`` with ``|a| < rbar``, the product of the per-axis kernels of
  ``[-a_i, a_i]`` keeps the ego in the box ``[-a, a]``, inside the ball; it is inside ``K`` where
  the other VTOLs' known trajectories stay more than ``2 r_d`` from that box. The inner bound is
  the union over a grid of half-widths, evaluated per state through the smallest grid half-width
  per axis whose kernel holds the axis's state (the kernels grow with ``a``).

Everything here is numpy float64; :func:`compare_learned_kernel` alone imports the RL code.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..tabular import polygon

# ------------------------------------------------------------------------------------------------
# The other VTOLs, the building and the domain versus the target ball


def _others_pbar(problem) -> np.ndarray:
    return np.array([problem.pbar_1, problem.pbar_2], dtype=float)  # [2, 3]


def others_step(problem, p: np.ndarray, v: np.ndarray, pbar: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One step of the other VTOLs' clipped PD law (as in ``envs.vtol``), any shape ``[..., 3]``."""
    amax = problem.other_accel_max
    a = np.clip(problem.kp * (pbar - p) - problem.kd * v, -amax, amax)
    return p + problem.dt * v, v + problem.dt * a


def pd_tail_bound(problem, eps: float, horizon: int = 5000) -> float:
    """A bound ``rho`` on ``|p_k - pbar|_2`` for every later step, once every axis has
    ``max(|p - pbar|, |v|) <= eps``; ``inf`` when the saturation could be reached again.

    In the unsaturated region the per-axis error ``(e, v)`` evolves linearly by
    ``M = [[1, dt], [-dt kp, 1 - dt kd]]``. With ``c = sup_k ||M^k||_inf``, ``||(e, v)_k||_inf <=
    c eps`` as long as every step is unsaturated, and it is if ``(kp + kd) c eps <= a_max``
    (induction), so ``|p_k - pbar|_2 <= sqrt(3) c eps`` forever.
    """
    dt, kp, kd = problem.dt, problem.kp, problem.kd
    m = np.array([[1.0, dt], [-dt * kp, 1.0 - dt * kd]])
    if max(abs(np.linalg.eigvals(m))) >= 1:
        return np.inf
    power, c = np.eye(2), 1.0
    for _ in range(horizon):
        power = power @ m
        c = max(c, float(np.abs(power).sum(1).max()))
    if np.abs(power).sum(1).max() > 1e-9:  # the horizon did not cover the transient
        return np.inf
    if (kp + kd) * c * eps > problem.other_accel_max:
        return np.inf
    return float(np.sqrt(3.0) * c * eps)


@dataclasses.dataclass(frozen=True)
class OtherDistances:
    """Per sample and other VTOL: the smallest distance, over all future steps, to a set."""

    min_distance: np.ndarray  # [n, 2]: over steps 0..steps (exact)
    tail_lower_bound: float  # lower bound of that distance at every later step (both VTOLs)
    steps: int

    def can_collide(self, clearance: float) -> np.ndarray:
        """``[n, 2]``: whether the other VTOL can come within ``clearance`` of the set (exact when
        ``tail_lower_bound > clearance``, checked by the callers)."""
        return self.min_distance <= clearance


def other_vtols_min_distance(
    problem,
    x: np.ndarray,
    half_widths: np.ndarray | None = None,
    steps: int = 150,
) -> OtherDistances:
    """For states ``x`` ``[n, 18]``: the other VTOLs' smallest future distance to the target ball
    (``half_widths=None``), or to the boxes ``target centre + [-a, a]``, ``a = half_widths`` ``[n, 3]``.

    The other VTOLs are deterministic; steps ``0..steps`` are simulated, the rest is bounded by
    :func:`pd_tail_bound` around their way points (valid for any set inside the ball).
    """
    center = np.asarray(problem.target_center, dtype=float)
    pbar = _others_pbar(problem)
    p = np.stack((x[:, 6:9], x[:, 12:15]), axis=1)  # [n, 2, 3]
    v = np.stack((x[:, 9:12], x[:, 15:18]), axis=1)

    def distance(p):
        rel = p - center
        if half_widths is None:
            return np.linalg.norm(rel, axis=-1) - problem.target_radius
        return np.linalg.norm(np.maximum(np.abs(rel) - half_widths[:, None, :], 0.0), axis=-1)

    best = distance(p)
    for _ in range(steps):
        p, v = others_step(problem, p, v, pbar)
        best = np.minimum(best, distance(p))
    eps = float(max(np.abs(p - pbar).max(), np.abs(v).max())) if len(x) else 0.0
    rho = pd_tail_bound(problem, eps)
    tail = float(np.min(np.linalg.norm(pbar - center, axis=-1)) - rho - problem.target_radius)
    return OtherDistances(best, tail, steps)


def _axis_sweep(problem, body: int, axis: int, p, v, steps: int = 150) -> tuple[np.ndarray, np.ndarray]:
    """The lowest and highest value one coordinate of other VTOL ``body`` (1 or 2) takes over steps
    ``0..steps`` from starts ``(p, v)`` of that axis (each axis is its own PD system)."""
    pbar = _others_pbar(problem)[body - 1, axis]
    p, v = np.asarray(p, dtype=float), np.asarray(v, dtype=float)
    lo, hi = p.copy(), p.copy()
    for _ in range(steps):
        p, v = others_step(problem, p, v, pbar)
        lo, hi = np.minimum(lo, p), np.maximum(hi, p)
    return lo, hi


def _axis_box(problem, body: int, axis: int) -> tuple[float, float, float, float]:
    low, high = problem.sample_bounds
    i = 6 * body + axis
    return low[i], high[i], low[i + 3], high[i + 3]


def axis_reach(problem, body: int, axis: int, n: int = 201, steps: int = 150) -> dict:
    """The range one coordinate of other VTOL ``body`` sweeps over all future steps, from an
    ``n x n`` grid of its (position, velocity) sampling box, and where it is attained."""
    p_lo, p_hi, v_lo, v_hi = _axis_box(problem, body, axis)
    pos, vel = np.meshgrid(np.linspace(p_lo, p_hi, n), np.linspace(v_lo, v_hi, n))
    lo, hi = _axis_sweep(problem, body, axis, pos.ravel(), vel.ravel(), steps)
    k_lo, k_hi = int(np.argmin(lo)), int(np.argmax(hi))
    return {
        "min": float(lo[k_lo]),
        "min_from": (float(pos.ravel()[k_lo]), float(vel.ravel()[k_lo])),
        "max": float(hi[k_hi]),
        "max_from": (float(pos.ravel()[k_hi]), float(vel.ravel()[k_hi])),
        "grid_lo": lo.reshape(n, n),  # [velocity, position]
        "grid_hi": hi.reshape(n, n),
    }


@dataclasses.dataclass(frozen=True)
class AxisCorner:
    """Starts of one axis of another VTOL from which that coordinate can come within ``clearance``
    of the target centre: inside ``[p_from, p_to] x [v_from, v_to]`` (empty: ``fraction == 0``)."""

    body: int
    axis: int
    p_from: float
    p_to: float
    v_from: float
    v_to: float
    fraction: float  # of the axis's (position, velocity) box


def collision_corner(problem, body: int, axis: int, clearance: float, n: int = 201, steps: int = 150):
    """The corner of the axis's sampling box that can bring the coordinate within ``clearance`` of
    the target centre (``||p - pbar|| >= |p_axis - pbar_axis|``: outside it, no collision).

    For a box on one side of the centre, the coordinate's extreme towards the centre is monotone in
    the start's position and velocity (checked on an ``n x n`` grid), so the set is an upper (or
    lower) set, inside the box spanned by its two edge thresholds, found by bisection.
    """
    p_lo, p_hi, v_lo, v_hi = _axis_box(problem, body, axis)
    c = problem.target_center[axis]
    if p_hi <= c - clearance:
        sign = 1.0  # the box lies below the centre
    elif p_lo >= c + clearance:
        sign = -1.0
    else:
        return AxisCorner(body, axis, p_lo, p_hi, v_lo, v_hi, 1.0)  # the box itself reaches the centre

    def toward(p, v):  # the farthest signed excursion towards the centre (> -clearance: reaches it)
        lo, hi = _axis_sweep(problem, body, axis, p, v, steps)
        return hi - c if sign > 0 else c - lo

    pos, vel = np.meshgrid(np.linspace(p_lo, p_hi, n), np.linspace(v_lo, v_hi, n))
    reach = toward(pos.ravel(), vel.ravel()).reshape(n, n)
    if (sign * np.diff(reach, axis=1)).min() < -1e-12 or (sign * np.diff(reach, axis=0)).min() < -1e-12:
        raise RuntimeError(f"VTOL {body} axis {axis}: the reach is not monotone in the start")
    # the reach grows towards the corner (p_far, v_far) nearest the centre and fastest towards it
    p_far, v_far = (p_hi, v_hi) if sign > 0 else (p_lo, v_lo)
    p_start, v_start = (p_lo, v_lo) if sign > 0 else (p_hi, v_hi)
    if toward(p_far, v_far) <= -clearance:
        return AxisCorner(body, axis, p_far, p_far, v_far, v_far, 0.0)

    def edge(f, a, b):  # where f crosses the threshold between a (below, or a itself) and b (above)
        if f(a) > -clearance:
            return a
        for _ in range(60):
            m = 0.5 * (a + b)
            a, b = (a, m) if f(m) > -clearance else (m, b)
        return a

    p_near = edge(lambda q: toward(q, v_far), p_start, p_far)
    v_near = edge(lambda w: toward(p_far, w), v_start, v_far)
    p_from, p_to = sorted((p_near, p_far))
    v_from, v_to = sorted((v_near, v_far))
    fraction = (p_to - p_from) * (v_to - v_from) / ((p_hi - p_lo) * (v_hi - v_lo))
    return AxisCorner(body, axis, p_from, p_to, v_from, v_to, float(fraction))


def center_distance_bound(problem, body: int, steps: int = 150) -> float:
    """A lower bound on ``||p_body - pbar||`` at every step from every start in the sampling box:
    per axis, the distance from the centre to the range the coordinate sweeps (its extremes are
    attained at the box's corners, where the reach is monotone: :func:`collision_corner`)."""
    c = np.asarray(problem.target_center, dtype=float)
    gaps = []
    for axis in range(3):
        p_lo, p_hi, v_lo, v_hi = _axis_box(problem, body, axis)
        lo, _ = _axis_sweep(problem, body, axis, [p_lo], [v_lo], steps)
        _, hi = _axis_sweep(problem, body, axis, [p_hi], [v_hi], steps)
        gaps.append(max(float(lo[0]) - c[axis], c[axis] - float(hi[0]), 0.0))
    return float(np.linalg.norm(gaps))


def collision_share(problem, n: int = 200_000, seed: int = 0, steps: int = 150) -> dict:
    """The share of the sampling box of the other VTOLs from which one of them can come within
    ``2 r_d`` of some point of T (``rbar + 2 r_d`` of ``pbar``), per VTOL and for either.

    Per VTOL, the smallest per-axis corner (:func:`collision_corner`) contains every such start;
    ``n`` uniform starts in it (the other coordinates uniform in their box) are simulated exactly
    and the share is ``corner fraction x hit rate``. The two VTOLs are independent.
    """
    clearance = problem.target_radius + 2 * problem.vtol_radius
    rng = np.random.default_rng(seed)
    low, high = (np.asarray(b, dtype=float) for b in problem.sample_bounds)
    out = {"corners": {}}
    shares = []
    for body in (1, 2):
        corner = min(
            (collision_corner(problem, body, a, clearance) for a in range(3)), key=lambda c: c.fraction
        )
        out["corners"][body] = corner
        bound = center_distance_bound(problem, body)
        if corner.fraction == 0.0 or bound > clearance:
            shares.append(0.0)
            out[body] = {"share": 0.0, "hits": 0, "samples": 0, "center_distance_bound": bound}
            continue
        x = low + rng.random((n, len(low))) * (high - low)
        i = 6 * body + corner.axis
        x[:, i] = rng.uniform(corner.p_from, corner.p_to, n)
        x[:, i + 3] = rng.uniform(corner.v_from, corner.v_to, n)
        dist = other_vtols_min_distance(problem, x, steps=steps)
        if dist.tail_lower_bound <= 2 * problem.vtol_radius:
            raise RuntimeError("the other VTOLs' tail is not bounded away from T: simulate more steps")
        hit = dist.can_collide(2 * problem.vtol_radius)[:, body - 1]
        share = corner.fraction * float(hit.mean())
        shares.append(share)
        out[body] = {
            "center_distance_bound": bound,
            "share": share,
            "hits": int(hit.sum()),
            "samples": n,
            "min_distance": float(dist.min_distance[:, body - 1].min()),
            "standard_error": corner.fraction * float(np.sqrt(hit.mean() * (1 - hit.mean()) / n)),
            "hit_box": (x[hit].min(0), x[hit].max(0)) if hit.any() else None,
        }
    out["either"] = 1.0 - (1.0 - shares[0]) * (1.0 - shares[1])
    return out


def static_clearances(problem) -> dict[str, float]:
    """How far the building and the domain box clear the target ball, minus their safety distance
    (``> 0``: ``l > 0`` from them at every point of T)."""
    c = np.asarray(problem.target_center, dtype=float)
    r = problem.target_radius
    building = float(np.linalg.norm(c[:2] - np.asarray(problem.building_center)))
    return {
        "building": building - r - (problem.building_radius + problem.vtol_radius),
        "domain_xy": float(problem.domain_xy - np.abs(c[:2]).max() - r),
        "domain_z": float(problem.domain_z - abs(c[2]) - r),
    }


# ------------------------------------------------------------------------------------------------
# The ego's per-axis game


def axis_game(problem, axis: int) -> polygon.LinearGame:
    """The ego's axis ``axis`` without the speed clip: ``p' = p + dt v``, ``v' = v + dt (u + d)``
    (explicit Euler: ``B = [0, dt]``); the wind acts on x and y only."""
    dt = problem.dt
    d = problem.d_max if axis < 2 else 0.0
    return polygon.LinearGame(
        np.array([[1.0, dt], [0.0, 1.0]]), np.array([0.0, dt]), -problem.u_max, problem.u_max, -d, d
    )


def braking_speed_bound(problem, axis: int, half_width: float) -> float:
    """An upper bound on ``|v|`` in the kernel of ``[-a, a]`` of the *clipped* axis game.

    Against the wind ``d = d_max * sign(v_0)`` (``d = 0`` on z) every control gives
    ``v_{k+1} >= v_k - dt (u_max - d_max)`` (for ``v_0 > 0``; clipping at ``+vmax`` cannot break it
    since ``v_k <= vmax``), so ``p_n >= -a + dt sum_k max(v_0 - k dt a_net, 0)``; the kernel needs
    that sum ``<= 2a``. Returns the largest ``v_0`` that allows it.
    """
    dt = problem.dt
    decel = problem.u_max - (problem.d_max if axis < 2 else 0.0)
    if decel <= 0:
        return np.inf

    def travel(v0):
        k = np.arange(int(v0 / (dt * decel)) + 2)
        return dt * np.maximum(v0 - k * dt * decel, 0.0).sum()

    lo, hi = 0.0, 1.0
    while travel(hi) <= 2 * half_width:
        hi *= 2
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if travel(mid) <= 2 * half_width else (lo, mid)
    return hi


def clip_inactive_margin(problem, axis: int, half_width: float) -> float:
    """``vmax - dt (u_max + d_max) - braking_speed_bound``: where ``> 0`` the speed clip never acts
    from a state of either kernel (clipped or not), so both are invariant for the other game and
    they are equal; the linear polygon recursion is then exact for the clipped ego."""
    d = problem.d_max if axis < 2 else 0.0
    step = problem.dt * (problem.u_max + d)
    return problem.ego_speed_max - step - braking_speed_bound(problem, axis, half_width)


def _chains(poly: np.ndarray) -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """The lower and upper boundary chains of a CCW convex polygon, each with increasing x."""
    n = len(poly)
    x, y = poly[:, 0], poly[:, 1]
    left_low, right_low = np.lexsort((y, x))[0], np.lexsort((y, -x))[0]
    right_high, left_high = np.lexsort((-y, -x))[0], np.lexsort((-y, x))[0]

    def walk(i, j):
        idx = [i]
        while idx[-1] != j:
            idx.append((idx[-1] + 1) % n)
        return np.array(idx)

    lower = walk(left_low, right_low)
    upper = walk(right_high, left_high)[::-1]
    return (x[lower], y[lower]), (x[upper], y[upper])


@dataclasses.dataclass(frozen=True)
class AxisKernels:
    """The exact kernels of ``[-a, a]`` of one axis game for increasing half-widths ``a``."""

    axis: int
    half_widths: np.ndarray
    recursions: list[polygon.Recursion]

    @property
    def polygons(self) -> list[np.ndarray]:
        return [r.polygon for r in self.recursions]

    def contains(self, index: int, p: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Whether ``(p, v)`` lies in the kernel of ``half_widths[index]`` (interior)."""
        poly = self.polygons[index]
        if len(poly) < 3:
            return np.zeros(np.shape(p), dtype=bool)
        (xl, yl), (xu, yu) = _chains(poly)
        inside = (p > xl[0]) & (p < xl[-1])
        return inside & (v > np.interp(p, xl, yl)) & (v < np.interp(p, xu, yu))

    def smallest_half_width(self, p: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Per state, the smallest grid half-width whose kernel holds it (``inf``: none)."""
        out = np.full(np.shape(p), np.inf)
        for k in range(len(self.half_widths) - 1, -1, -1):  # nested kernels: the last hit is the smallest
            out = np.where(self.contains(k, p, v), self.half_widths[k], out)
        return out

    def max_abs_speed(self) -> float:
        return max((float(np.abs(q[:, 1]).max()) for q in self.polygons if len(q)), default=0.0)


def axis_kernels(problem, axis: int, half_widths) -> AxisKernels:
    """The kernels of ``[-a, a] x [-vmax, vmax]`` for each ``a``; raises if one is not exact, or if
    the speed clip could act in one (then the linear recursion would not be the clipped game's)."""
    game, vmax = axis_game(problem, axis), problem.ego_speed_max
    recursions = []
    for a in half_widths:
        rec = polygon.robust_kernel(game, polygon.box(-a, a, -vmax, vmax), tolerance=1e-13)
        if not rec.converged or rec.checks["not_invariant"] > 1e-12:
            raise RuntimeError(f"axis {axis}: the kernel of [-{a}, {a}] did not converge: {rec.checks}")
        if clip_inactive_margin(problem, axis, a) <= 0:
            raise RuntimeError(f"axis {axis}: the speed clip may act in the kernel of [-{a}, {a}]")
        recursions.append(rec)
    return AxisKernels(axis, np.asarray(half_widths, dtype=float), recursions)


@dataclasses.dataclass(frozen=True)
class EgoKernels:
    """The outer kernel (``a = rbar``) and a grid of half-widths, for x, y (wind) and z (no wind)."""

    outer: tuple[AxisKernels, AxisKernels]  # (wind axes, z)
    grid: tuple[AxisKernels, AxisKernels]

    @staticmethod
    def build(problem, grid_size: int = 100) -> EgoKernels:
        r = problem.target_radius
        grid = r * np.arange(1, grid_size + 1) / grid_size
        grid = grid[grid < r]  # |a|_2 < rbar needs every a_i < rbar
        outer = tuple(axis_kernels(problem, axis, [r]) for axis in (0, 2))
        return EgoKernels(outer, tuple(axis_kernels(problem, axis, grid) for axis in (0, 2)))

    @staticmethod
    def _family(pair, axis):
        return pair[0] if axis < 2 else pair[1]

    def in_outer(self, problem, x: np.ndarray) -> np.ndarray:
        """T ∩ (every axis in its kernel of ``[-rbar, rbar]``), at states ``x`` ``[n, 18]``."""
        rel = x[:, 0:3] - np.asarray(problem.target_center)
        ok = np.linalg.norm(rel, axis=1) < problem.target_radius
        for axis in range(3):
            ok &= self._family(self.outer, axis).contains(0, rel[:, axis], x[:, 3 + axis])
        return ok

    def smallest_half_widths(self, problem, x: np.ndarray) -> np.ndarray:
        """``[n, 3]``: per axis, the smallest grid half-width whose kernel holds the ego's axis state."""
        rel = x[:, 0:3] - np.asarray(problem.target_center)
        return np.stack(
            [self._family(self.grid, a).smallest_half_width(rel[:, a], x[:, 3 + a]) for a in range(3)], 1
        )


# ------------------------------------------------------------------------------------------------
# T-states, and the bounds on them


def sample_target_states(problem, n: int, seed: int = 0) -> np.ndarray:
    """``n`` states uniform on the sampling box conditioned on ``g > 0``: the ego's position uniform
    in the target ball (which lies inside the box), everything else uniform in its box."""
    rng = np.random.default_rng(seed)
    low, high = (np.asarray(b, dtype=float) for b in problem.sample_bounds)
    x = low + rng.random((n, len(low))) * (high - low)
    direction = rng.normal(size=(n, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    radius = problem.target_radius * rng.random(n) ** (1 / 3)
    x[:, 0:3] = np.asarray(problem.target_center) + direction * radius[:, None]
    return x


@dataclasses.dataclass(frozen=True)
class Bounds:
    """Per T-state: the outer and inner bound, and where the other VTOLs can interfere."""

    x: np.ndarray
    outer: np.ndarray  # [n] in the outer bound (inside T)
    inner: np.ndarray  # [n] in the inner bound (box kernels inside T, others clear of the box)
    inner_boxes: np.ndarray  # [n] in the union of box kernels, others ignored
    half_widths: np.ndarray  # [n, 3] smallest grid half-widths
    can_collide: np.ndarray  # [n, 2] another VTOL can come within 2 r_d of some point of T
    ball_distance: np.ndarray  # [n, 2] their smallest future distance to the ball
    tail_lower_bound: float  # their distance to the ball after the simulated steps is at least this
    clearances: dict[str, float]


def kernel_bounds(problem, x: np.ndarray, kernels: EgoKernels, steps: int = 150) -> Bounds:
    """The outer and inner bound, and the collision analysis, at the T-states ``x`` ``[n, 18]``."""
    two_r = 2 * problem.vtol_radius
    ball = other_vtols_min_distance(problem, x, steps=steps)
    if ball.tail_lower_bound <= two_r:
        raise RuntimeError("the other VTOLs' tail is not bounded away from T: simulate more steps")
    a = kernels.smallest_half_widths(problem, x)
    boxes = (a**2).sum(1) < problem.target_radius**2
    inner = boxes.copy()
    near = np.flatnonzero(boxes & ball.can_collide(two_r).any(1))
    if len(near):  # the box must stay clear of the other VTOLs' known trajectories
        box = other_vtols_min_distance(problem, x[near], half_widths=a[near], steps=steps)
        inner[near] = (box.min_distance > two_r).all(1)
    clear = static_clearances(problem)
    if min(clear.values()) <= 0:
        raise RuntimeError(f"the building or the domain reaches into T: {clear}")
    return Bounds(
        x,
        kernels.in_outer(problem, x),
        inner,
        boxes,
        a,
        ball.can_collide(two_r),
        ball.min_distance,
        ball.tail_lower_bound,
        clear,
    )


# ------------------------------------------------------------------------------------------------
# Policies for trajectory checks


def braking_control(problem, x: np.ndarray, gain: float = 1.0) -> np.ndarray:
    """Per axis, steer the velocity to ``-gain * p`` as fast as the control allows:
    ``u = clip((-gain p - v) / dt, -u_max, u_max)``, full braking far from it (``[n, 3]``)."""
    rel = x[:, 0:3] - np.asarray(problem.target_center)
    return np.clip((-gain * rel - x[:, 3:6]) / problem.dt, -problem.u_max, problem.u_max)


def outward_wind(problem, x: np.ndarray) -> np.ndarray:
    """Per wind axis, the full wind pushing the ego away from the target centre (``[n, 2]``)."""
    rel = x[:, 0:2] - np.asarray(problem.target_center[:2])
    return problem.d_max * np.where(rel >= 0, 1.0, -1.0)


def step(problem, x: np.ndarray, u: np.ndarray, d: np.ndarray) -> np.ndarray:
    """The VTOL's step (``envs.vtol``) in float64 through torch."""
    import torch

    t = torch.as_tensor
    return problem.step(t(x), t(u), t(d)).numpy()


# ------------------------------------------------------------------------------------------------
# A learned stage-H kernel against the bounds


def compare_learned_kernel(problem, where, bounds: Bounds, threshold: float | None = None, batch: int = 8192):
    """The learned kernel ``transform_hg(H, g, threshold) > 0`` of a stage-H checkpoint (file or run
    directory) at the bounds' T-states: its share of T, its precision against the outer bound
    (share of claimed states inside it) and its recall of the inner bound (share of inner-bound
    states it claims). ``threshold`` defaults to the checkpoint's ``algo.hg_threshold`` (else 0)."""
    import torch

    from ..checkpoint import load_stage
    from ..targets import transform_hg

    nets, ckpt = load_stage(problem, where, "H")
    if threshold is None:
        threshold = float(ckpt.get("hg_threshold", 0.0))
    value = nets.value()
    claimed = []
    with torch.no_grad():
        for start in range(0, len(bounds.x), batch):
            x = torch.as_tensor(bounds.x[start : start + batch], dtype=torch.float32)
            h = value(x).squeeze(-1)
            claimed.append((transform_hg(h, problem.target_margin(x), threshold) > 0).numpy())
    claimed = np.concatenate(claimed)
    n_claimed, n_inner = int(claimed.sum()), int(bounds.inner.sum())
    return {
        "path": ckpt["path"],
        "threshold": threshold,
        "share": float(claimed.mean()),
        "precision_outer": float(bounds.outer[claimed].mean()) if n_claimed else float("nan"),
        "recall_inner": float(claimed[bounds.inner].mean()) if n_inner else float("nan"),
        "claimed_outside_outer": float((claimed & ~bounds.outer).mean()),
        "inner_not_claimed": float((bounds.inner & ~claimed).mean()),
        "claimed": claimed,
    }
